# A spec not written for the paper, the coupled case at a larger size: four UR5 arms, two
# facing pairs side by side, hold one rigid frame. Loops "hold_a" (l1 to r1), "hold_b" (l1
# to l2) and "hold_c" (r1 to r2) couple all four robots into one block of 24 joints; "reach"
# places l1's tool in the world. Three levels as in two_arm_carry: the grasps (18 rows), the
# frame's height (an inequality) and a table-profiled sideways motion, then the posture.
# No uncertainty, no measurements. (make bench times it beside two_arm_carry.)
task: four_arm_carry
description: Four arms holding one frame; three coupling loops, one block of 24 joints.

robots:
  l1:
    urdf: robots/ur5.urdf
    base: {xyz: [0, -0.45, 0]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [1.2, -1.9, 1.9, -1.6, -1.57, 0.3]
  r1:
    urdf: robots/ur5.urdf
    base: {xyz: [0, 0.45, 0], rpy: [0, 0, pi]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [1.2, -1.9, 1.9, -1.6, -1.57, 0.3]
  l2:
    urdf: robots/ur5.urdf
    base: {xyz: [0.9, -0.45, 0]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [1.2, -1.9, 1.9, -1.6, -1.57, 0.3]
  r2:
    urdf: robots/ur5.urdf
    base: {xyz: [0.9, 0.45, 0], rpy: [0, 0, pi]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [1.2, -1.9, 1.9, -1.6, -1.57, 0.3]

frames:
  table: {on: world, xyz: [0.4, 0.0, 0.0]}
  g_l1: {on: l1/tool0}
  g_r1: {on: r1/tool0}
  g_l2: {on: l2/tool0}
  g_r2: {on: r2/tool0}

loops:
  hold_a:
    o1: g_l1
    o2: g_r1
    features: {ax: -0.14, ay: -0.1, az: 0.0, aa: 3.14, ab: 0.0, ac: 0.0}
    o1_to_f1:
      - {tx: ax}
      - {ty: ay}
      - {tz: az}
    f1_to_f2:
      - {euler_zxy: [aa, ab, ac]}
    f2_to_o2: []
  hold_b:
    o1: g_l1
    o2: g_l2
    features: {bx: 0.0, by: 0.9, bz: 0.0, ba: 0.0, bb: 0.0, bc: 0.0}
    o1_to_f1:
      - {tx: bx}
      - {ty: by}
      - {tz: bz}
    f1_to_f2:
      - {euler_zxy: [ba, bb, bc]}
    f2_to_o2: []
  hold_c:
    o1: g_r1
    o2: g_r2
    features: {cx: 0.0, cy: 0.9, cz: 0.0, ca: 0.0, cb: 0.0, cc: 0.0}
    o1_to_f1:
      - {tx: cx}
      - {ty: cy}
      - {tz: cz}
    f1_to_f2:
      - {euler_zxy: [ca, cb, cc]}
    f2_to_o2: []
  reach:
    o1: table
    o2: g_l1
    features: {rx: -0.37, ry: -0.08, rz: 0.41, ra: 0.0, rb: 0.0, rc: 0.0}
    o1_to_f1:
      - {tx: rx}
      - {ty: ry}
      - {tz: rz}
    f1_to_f2:
      - {euler_zxy: [ra, rb, rc]}
    f2_to_o2: []

outputs:
  a_x: ax
  a_y: ay
  a_z: az
  a_a: aa
  a_b: ab
  a_c: ac
  b_x: bx
  b_y: by
  b_z: bz
  b_a: ba
  b_b: bb
  b_c: bc
  c_x: cx
  c_y: cy
  c_z: cz
  c_a: ca
  c_b: cb
  c_c: cc
  height: rz
  side: ry

constraints:
  - {output: a_x, equal: nominal, gain: 4.0}
  - {output: a_y, equal: nominal, gain: 4.0}
  - {output: a_z, equal: nominal, gain: 4.0}
  - {output: a_a, equal: nominal, gain: 4.0}
  - {output: a_b, equal: nominal, gain: 4.0}
  - {output: a_c, equal: nominal, gain: 4.0}
  - {output: b_x, equal: nominal, gain: 4.0}
  - {output: b_y, equal: nominal, gain: 4.0}
  - {output: b_z, equal: nominal, gain: 4.0}
  - {output: b_a, equal: nominal, gain: 4.0}
  - {output: b_b, equal: nominal, gain: 4.0}
  - {output: b_c, equal: nominal, gain: 4.0}
  - {output: c_x, equal: nominal, gain: 4.0}
  - {output: c_y, equal: nominal, gain: 4.0}
  - {output: c_z, equal: nominal, gain: 4.0}
  - {output: c_a, equal: nominal, gain: 4.0}
  - {output: c_b, equal: nominal, gain: 4.0}
  - {output: c_c, equal: nominal, gain: 4.0}
  - {output: height, at_least: 0.45, gain: 2.0, level: 2}
  - {output: side, equal: {table: [[0, 0.0], [0.5, 0.05], [1.0, -0.05]]}, gain: 2.0, level: 2}
  - {output: q, equal: nominal, gain: 1.0, weight: 0.01, level: 3}

measurements: {}
