# The paper's example task (Smits, De Laet, Claes, Bruyninckx, De Schutter: "iTASC: a tool for
# multi-sensor integration in robot manipulation"): two 6-DOF arms; robot 1 holds a 2.5D
# workpiece of unknown contour and camera 1, robot 2 holds a probe through a force/torque
# sensor, camera 2 and a laser distance sensor; a laser scanner in the cell tracks people.
#
# Frames (world: z up; robot 1 at the origin, robot 2 facing it at x = 1.3 m; people behind
# robot 1, at x < -3 m):
#   workpiece  o1 of loops a, b, c, d: on the front face of the plate, z along its normal
#              (pointing at robot 2), x horizontal, y up
#   probe      o2 of loop a: the probe's contact point, z along the probe axis, out of the plate
#   laser      o2 of loop d: the laser distance sensor, z back along its beam
#   camera1    f1 of loop c: z along the principal ray, x up in the image
#   person     o2 of loops b and c: on the floor at the closest person, world orientation
# Sign convention: f1^a's y axis is the outward contour normal, so the probe centre lies at
# y_a > 0 and the indentation is R - y_a (the paper writes y^a - R with y^a measured inward).
task: contour_following
description: Unknown contour following with force control, a minimum distance to the closest person, and camera 1 pointing at that person.

robots:
  robot1:
    urdf: robots/ur5.urdf
    base: {xyz: [0, 0, 0]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [-0.0196, -1.3328, 0.9611, 0.3717, 1.5512, 0.0]
  robot2:
    urdf: robots/ur5.urdf
    base: {xyz: [1.3, 0, 0], rpy: [0, 0, pi]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    # the probe turns once about its axis in a lap (the four corners all turn it the same
    # way): wrist 3 starts at its lower limit (-2 pi), so that the lap ends near 0 and not
    # at the upper limit, where the joint limits would stop the probe's turn
    q_nominal: [-0.4808, -1.4902, 1.4191, 0.0711, 1.09, -2 * pi]

constants:
  R: 0.01          # probe radius, m
  K: 5000.0        # contact stiffness, N/m (30 N at 6 mm, as in the paper)

frames:
  workpiece: {on: robot1/tool0, xyz: [0, 0, 0.1]}
  camera1:   {on: robot1/tool0, xyz: [0, 0.08, 0], rpy: [-3.1167, -0.2522, 1.5646]}
  probe:     {on: robot2/tool0, xyz: [0, 0, 0.15], rpy: [pi, 0, 0]}
  laser:     {on: robot2/tool0, xyz: [0, 0.04, 0.05], rpy: [pi, 0, 0]}
  camera2:   {on: robot2/tool0, xyz: [0, 0.09, 0.02], rpy: [0.605, 0, 0]}   # at the contact point
  person:    {on: world, motion: [{tx: x_p}, {ty: y_p}]}
  person_head: {on: person, xyz: [0, 0, 1.7], rpy: [0, -pi/2, 0]}

uncertainty:
  contour:                 # real contour frame = modelled * Ty(y_u) Rz(theta_u)
    coords: [y_u, theta_u]
    model: constant
    sigma0: [0.002, 0.05]
    process_noise: [0.005, 0.3]  # the contour turns up to 1 cm/s / 3 cm = 0.33 rad/s
  front_plane:             # real front plane = modelled * Tz(h_u) Rx(alpha_u) Ry(beta_u)
    coords: [h_u, alpha_u, beta_u]
    model: constant
    sigma0: [0.003, 0.02, 0.02]
    reset_after: 0.5       # no laser distance for 0.5 s: back to zero, as the paper does
  friction:                # the friction angle: the contact force leans this much off the
    coords: [phi_f]        # normal, against the sliding (z2 reads it; camera 2's z3 does not)
    model: constant
    sigma0: [0.1]
    process_noise: [0.002]
  person:                  # closest person's position on the floor, world frame
    coords: [x_p, y_p]
    model: constant_velocity
    mean0: [-3.6, 0.0]
    sigma0: [0.5, 0.5]
    process_noise: [0.5, 0.5]
    external: true         # fed by the laser-scanner people tracker

loops:
  a:                       # contour following (Fig. 2a)
    o1: workpiece
    o2: probe
    features: {z_a: -0.01, s_a: 0.0, y_a: 0.004, theta_a: 0.0, phi_a: 0.0, psi_a: 0.0}
    o1_to_f1:
      - {tz: h_u}
      - {rx: alpha_u}
      - {ry: beta_u}
      - {tz: z_a}
      - {contour: s_a, start: [0.0, -0.1, pi], feedforward: curvature}  # velocity level only
      - {ty: y_u}
      - {rz: theta_u}
    f1_to_f2:
      - {ty: y_a}
      - {euler_zxy: [theta_a, phi_a, psi_a]}
    f2_to_o2: []
  b:                       # minimum distance to the closest person (Fig. 2b)
    o1: workpiece
    o2: person
    features: {alpha_b: 1.5473, beta_b: -1.5708, gamma_b: 3.1416, z_b: 0.55, x_b: 4.25, theta_b: -0.0235}
    f1_to_o1:              # f1 on the floor below o1, z up, x towards the person
      - {tz: z_b}
      - {euler_zxz: [alpha_b, beta_b, gamma_b]}
    f1_to_f2:              # f2 at the person, x pointing back at f1
      - {tx: x_b}
      - {rz: pi}
    f2_to_o2:
      - {rz: theta_b}
  c:                       # camera 1 points at the closest person's head (Fig. 2c)
    o1: workpiece
    f1: camera1
    o2: person
    f2: person_head
    features: {x_c: 0.0, y_c: 0.0, z_c: 4.28, phi_c: 0.0, theta_c: 0.0, psi_c: 0.0}
    f1_to_f2:
      - {xyz: [x_c, y_c, z_c]}
      - {euler_xyz: [phi_c, theta_c, psi_c]}
  d:                       # laser distance to the front plane
    o1: workpiece
    o2: laser
    features: {x_d: 0.0, y_d: -0.06, theta_d: 3.1416, phi_d: 0.0, psi_d: 0.0, d_d: 0.09}
    o1_to_f1:              # f1: the laser spot on the real front plane
      - {tz: h_u}
      - {rx: alpha_u}
      - {ry: beta_u}
      - {tx: x_d}
      - {ty: y_d}
    f1_to_f2:
      - {euler_zxy: [theta_d, phi_d, psi_d]}
      - {tz: d_d}
    f2_to_o2: []

outputs:
  y1: z_a                  # contact depth below the front face
  y2: s_a                  # arc length: constrained at velocity level only
  y3: R - y_a              # indentation (force = K * y3)
  y4: theta_a              # probe orientation w.r.t. the contour tangent
  y5: phi_a                # probe axis perpendicular to the front plane
  y6: psi_a
  y7: x_b                  # horizontal distance to the closest person
  y8: x_c                  # closest person's head centred in camera 1's image
  y9: y_c
  y10: psi_c               # and upright

constraints:
  - {output: y1, equal: -0.01, gain: 2.0}
  - {output: y2, rate: 0.01}
  - {output: y3, equal: 0.006, gain: 4.0}
  - {output: y4, equal: 0.0, gain: 2.0}
  - {output: y5, equal: 0.0, gain: 2.0}
  - {output: y6, equal: 0.0, gain: 2.0}
  - {output: y7, at_least: 3.7, gain: 1.0, max_rate: 0.2}   # back off at 0.2 m/s at most
  - {output: y8, equal: 0.0, gain: 1.0, max_rate: 1.0}    # camera 1 slews at most 1 m/s
  - {output: y9, equal: 0.0, gain: 1.0, max_rate: 1.0}    # (of the head, 4 m away) when the
  - {output: y10, equal: 0.0, gain: 1.0, max_rate: 0.5}   # closest person switches
  - {output: q, equal: nominal, gain: 0.5, weight: 0.01, level: secondary}

measurements:
  z1: {expr: K * (R - y_a), sigma: 0.5, gate: 8}   # contact force magnitude, F/T sensor (N)
  z2: {expr: theta_a + phi_f, sigma: 0.02, gate: 8}  # tangent from the force direction (rad)
  z3: {expr: theta_a, sigma: 0.01}          # tangent from camera 2 (rad)
  z4: {expr: x_p, sigma: 0.05}              # closest person, people tracker (m)
  z5: {expr: y_p, sigma: 0.05}
  z6: {expr: d_d, sigma: 0.0005}            # laser distance to the front plane (m)
