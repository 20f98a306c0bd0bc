# Two laser rangefinders on the same beam, for the re-acquisition tests: both measure d_s (the
# plane's height h_u, one uncertainty group), so one can be checked against the other.
# laser_a has a regain_after of its own (10 cycles); laser_b the task's (estimation: 50).
task: two_lasers
description: One arm over a plane of uncertain height, two rangefinders on one beam.
robots:
  arm:
    urdf: robots/ur5.urdf
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [0, -pi/2, pi/2, -pi/2, -pi/2, 0]
frames:
  plane: {on: world, xyz: [0.5, 0.1, 0.0]}
  laser: {on: arm/tool0, xyz: [0, 0, 0.05], rpy: [pi, 0, 0]}
uncertainty:
  height:
    coords: [h_u]
    model: constant
    sigma0: [0.02]
    process_noise: [0.0001]
loops:
  spot:
    o1: plane
    o2: laser
    features: {x_s: 0.0, y_s: 0.0, theta_s: -1.5708, phi_s: 0.0, psi_s: 0.0, d_s: 0.38}
    o1_to_f1: [{tz: h_u}, {tx: x_s}, {ty: y_s}]
    f1_to_f2:
      - {euler_zxy: [theta_s, phi_s, psi_s]}
      - {tz: d_s}
    f2_to_o2: []
outputs:
  spot_x: x_s
  spot_y: y_s
  distance: d_s
constraints:
  - {output: spot_x, equal: 0.0, gain: 2.0}
  - {output: spot_y, equal: 0.0, gain: 2.0}
  - {output: distance, equal: 0.35, gain: 2.0}
  - {output: q, equal: nominal, gain: 1.0, weight: 0.01, level: secondary}
measurements:
  laser_a: {expr: d_s, sigma: 0.0005, regain_after: 10}
  laser_b: {expr: d_s, sigma: 0.0005}
estimation: {regain_after: 50}
