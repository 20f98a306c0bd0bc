# A spec not written for the paper: two UR5 arms facing each other carry one object (a closed
# chain through it: on the plant, the scenario welds a box to both grippers). Loop
# "hold" couples the two robots (their tools' relative pose); loop "reach" places robot 1's
# tool in the world. Three levels: the grasp, then the carried object's height (an inequality)
# and a table-profiled sideways motion, then the posture. No uncertainty, no measurements.
task: two_arm_carry
description: Two arms holding one object; coupled loops, three levels, no estimator.

robots:
  left:
    urdf: robots/ur5.urdf
    base: {xyz: [0, -0.45, 0]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [1.2, -1.9, 1.9, -1.6, -1.57, 0.3]
  right:
    urdf: robots/ur5.urdf
    base: {xyz: [0, 0.45, 0], rpy: [0, 0, pi]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [1.2, -1.9, 1.9, -1.6, -1.57, 0.3]

frames:
  table: {on: world, xyz: [0.4, 0.0, 0.0]}
  grip_l: {on: left/tool0}
  grip_r: {on: right/tool0}

loops:
  hold:
    o1: grip_l
    o2: grip_r
    features: {hx: -0.14, hy: -0.1, hz: 0.0, ha: 3.14, hb: 0.0, hc: 0.0}
    o1_to_f1:
      - {tx: hx}
      - {ty: hy}
      - {tz: hz}
    f1_to_f2:
      - {euler_zxy: [ha, hb, hc]}
    f2_to_o2: []
  reach:
    o1: table
    o2: grip_l
    features: {rx: -0.37, ry: -0.08, rz: 0.41, ra: 0.0, rb: 0.0, rc: 0.0}
    o1_to_f1:
      - {tx: rx}
      - {ty: ry}
      - {tz: rz}
    f1_to_f2:
      - {euler_zxy: [ra, rb, rc]}
    f2_to_o2: []

outputs:
  gap_x: hx
  gap_y: hy
  gap_z: hz
  twist_a: ha
  twist_b: hb
  twist_c: hc
  height: rz
  side: ry

constraints:
  - {output: gap_x, equal: nominal, gain: 4.0}
  - {output: gap_y, equal: nominal, gain: 4.0}
  - {output: gap_z, equal: nominal, gain: 4.0}
  - {output: twist_a, equal: nominal, gain: 4.0}
  - {output: twist_b, equal: nominal, gain: 4.0}
  - {output: twist_c, equal: nominal, gain: 4.0}
  - {output: height, at_least: 0.45, gain: 2.0, level: 2}
  - {output: side, equal: {table: [[0, 0.0], [0.5, 0.05], [1.0, -0.05]]}, gain: 2.0, level: 2}
  - {output: q, equal: nominal, gain: 1.0, weight: 0.01, level: 3}

measurements: {}
