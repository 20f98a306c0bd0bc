# A Franka Panda (7 DOF, from the example-robot-data package: package:// URIs, COLLADA visual
# and STL collision meshes, two finger joints the task does not use) traces a figure eight
# with the spot of a laser distance sensor on a table whose height and tilt are known only
# roughly. The three table coordinates are the uncertainty; the laser distance reveals them
# as the spot moves (at one spot only their combination along the beam is observable).
task: panda_figure
description: A 7-DOF arm traces a figure on an uncertain surface, estimated from laser distances.

robots:
  panda:
    # found on the package path: example-robot-data installs its robots under
    # site-packages/cmeel.prefix/share (or set package_path / $ITASCC_PACKAGE_PATH)
    urdf: package://example-robot-data/robots/panda_description/urdf/panda.urdf
    base: {xyz: [0, 0, 0]}
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
             panda_joint6, panda_joint7]
    q_nominal: [0, -0.3, 0, -2.2, 0, 1.9, 0.785]

frames:
  table: {on: world, xyz: [0.46, 0.0, 0.083]}      # the modelled table top
  laser: {on: panda/panda_hand_tcp, xyz: [0, 0, 0.02], rpy: [pi, 0, 0]}  # z back along the beam

uncertainty:
  table_pose:                # real table = modelled table * Tz(h) Rx(alpha) Ry(beta)
    coords: [h_u, alpha_u, beta_u]
    model: constant
    sigma0: [0.01, 0.03, 0.03]

loops:
  spot:
    o1: table
    o2: laser
    features: {x_s: 0.0, y_s: 0.0, theta_s: 0.0, phi_s: 0.0, psi_s: 0.0, d_s: 0.3}
    o1_to_f1:                # f1: the spot on the real table, z along its normal
      - {tz: h_u}
      - {rx: alpha_u}
      - {ry: beta_u}
      - {tx: x_s}
      - {ty: y_s}
    f1_to_f2:                # f2 = o2: the sensor, d_s back along the beam
      - {euler_zxy: [theta_s, phi_s, psi_s]}
      - {tz: d_s}
    f2_to_o2: []

outputs:
  spot_x: x_s                # the spot on the table, in the table's frame
  spot_y: y_s
  distance: d_s
  tilt_x: phi_s              # beam perpendicular to the table
  tilt_y: psi_s

constraints:                 # a figure eight: 12 cm by 8 cm, once every 10 s
  - {output: spot_x, equal: {sine: {amplitude: 0.06, frequency: 0.1}}, gain: 4.0}
  - {output: spot_y, equal: {sine: {amplitude: 0.04, frequency: 0.2}}, gain: 4.0}
  - {output: distance, equal: 0.3, gain: 4.0}
  - {output: tilt_x, equal: 0.0, gain: 4.0}
  - {output: tilt_y, equal: 0.0, gain: 4.0}
  - {output: q, equal: nominal, gain: 1.0, weight: 0.01, level: secondary}

measurements:
  laser_distance: {expr: d_s, sigma: 0.0005}
