# A spec of odd shapes for the structure tests: a pose loop on arm a, an arm b that no row
# moves (in no block), and a loop between two world frames whose output acts on no joint (a
# free row); an inequality at level 1, a measurement of the world loop.
task: odd_shapes
description: A pose loop on arm a, an idle arm b, and a loop between two world frames.
robots:
  a:
    urdf: robots/ur5.urdf
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [0.3, -1.6, 1.7, -1.7, -1.57, 0.2]
  b:
    urdf: robots/ur5.urdf
    base: {xyz: [2, 0, 0]}
    joints: [shoulder_pan_joint, shoulder_lift_joint]
    q_nominal: [0.1, -1.2]
frames:
  goal: {on: world, xyz: [0.42, 0.24, 0.4], rpy: [3.14, 0, -1.47]}
  tool: {on: a/tool0}
  marker: {on: world, motion: [{tx: mx}]}
uncertainty:
  drift:
    coords: [mx]
    model: constant
    sigma0: [0.01]
loops:
  reach:
    o1: goal
    o2: tool
    features: {x: 0.0, y: 0.0, z: 0.0, ea: 0.0, eb: 0.0, ec: 0.0}
    o1_to_f1: [{tx: x}, {ty: y}, {tz: z}]
    f1_to_f2: [{euler_zxy: [ea, eb, ec]}]
    f2_to_o2: []
  watch:
    o1: world
    o2: marker
    features: {wx: 0.0, wy: 0.0, wz: 0.0, wa: 0.0, wb: 0.0, wc: 0.0}
    o1_to_f1: [{tx: wx}, {ty: wy}, {tz: wz}]
    f1_to_f2: [{euler_zxy: [wa, wb, wc]}]
    f2_to_o2: []
outputs:
  px: x
  pz: z
  w: wx
constraints:
  - {output: px, equal: 0.02, gain: 2.0}
  - {output: pz, at_least: -0.01, gain: 2.0}
  - {output: w, equal: 0.0, gain: 1.0, level: 2}
measurements:
  seen: {expr: wx, sigma: 0.001}
