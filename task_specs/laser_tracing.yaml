# Laser tracing, in the style of De Laet et al., IROS 2007: a laser distance sensor on a UR5
# traces a figure on a plane whose pose is known only roughly. The plane's height and tilt are
# the uncertainty coordinates; the laser distance is the measurement that reveals them.
task: laser_tracing
description: One arm, one loop; the uncertain pose of a plane estimated from laser distances.

robots:
  arm:
    urdf: robots/ur5.urdf
    base: {xyz: [0, 0, 0]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [0, -pi/2, pi/2, -pi/2, -pi/2, 0]

frames:
  plane: {on: world, xyz: [0.5, 0.1, 0.0]}          # modelled pose of the table plane
  laser: {on: arm/tool0, xyz: [0, 0, 0.05], rpy: [pi, 0, 0]}   # z back along the beam

uncertainty:
  plane_pose:                # real plane = modelled plane * Tz(h) Rx(alpha) Ry(beta)
    coords: [h_u, alpha_u, beta_u]
    model: constant
    sigma0: [0.02, 0.05, 0.05]

loops:
  spot:
    o1: plane
    o2: laser
    features: {x_s: 0.0, y_s: 0.0, theta_s: -1.5708, phi_s: 0.0, psi_s: 0.0, d_s: 0.38}
    o1_to_f1:                # f1: the laser spot on the real plane, z along its normal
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
  spot_x: x_s                # the spot on the plane, in the plane's frame
  spot_y: y_s
  distance: d_s
  tilt_x: phi_s              # beam perpendicular to the plane
  tilt_y: psi_s

constraints:
  - {output: spot_x, equal: 0.0, gain: 2.0}
  - {output: spot_y, equal: 0.0, gain: 2.0}
  - {output: distance, equal: 0.35, gain: 2.0}
  - {output: tilt_x, equal: 0.0, gain: 2.0}
  - {output: tilt_y, equal: 0.0, gain: 2.0}
  - {output: q, equal: nominal, gain: 1.0, weight: 0.01, level: secondary}

measurements:
  laser_distance: {expr: d_s, sigma: 0.0005}
