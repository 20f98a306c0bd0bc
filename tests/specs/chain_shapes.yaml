# Loop shapes for the adjoint Jacobians' test (tests/test_closure_jacobian.py): a camera on a
# mid link of arm a with an uncertain mount (frame motions of uncertainty coordinates), seen
# from arm b's tool through inverted sub-chains (f2_to_f1, o2_to_f2) with amounts that are
# expressions of several coordinates; a loop on one arm through two declared feature frames
# (their common ancestor the arm's base, its links inverted on the way up), rpy and xyz
# motions, a rotation about a constant angle.
task: chain_shapes
description: Loops of unusual shapes across two arms, for the closure Jacobians.
robots:
  a:
    urdf: robots/ur5.urdf
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [0.3, -1.6, 1.7, -1.7, -1.57, 0.2]
  b:
    urdf: robots/ur5.urdf
    base: {xyz: [1.2, 0.1, 0], rpy: [0, 0, 3.0]}
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
    q_nominal: [0.1, -1.2, 1.5, -1.4, -1.5, 0.0]
frames:
  cam: {on: a/wrist_2_link, xyz: [0.02, -0.05, 0.07], rpy: [0.3, -0.2, 1.1], motion: [{rz: cu}, {tx: 0.5 * cx + 0.01}]}
  tip: {on: b/tool0, xyz: [0, 0, 0.1]}
  elbow_mark: {on: a/forearm_link, xyz: [0.1, 0.02, 0.05], motion: [{rx: 0.4}]}
  flange_mark: {on: a/tool0, rpy: [0.1, 0.2, 0.3]}
  a_base: {on: a/base_link, xyz: [0, 0, 0.05]}
  a_tool: {on: a/tool0}
uncertainty:
  mount:
    coords: [cu, cx]
    model: constant
    sigma0: [0.02, 0.01]
loops:
  see:
    o1: cam
    o2: tip
    features: {u: 0.1, v: -0.2, w: 1.0, a1: 0.0, a2: 0.0, a3: 0.0}
    o1_to_f1: [{xyz: [u, v, w + 0.5 * cu]}]
    f2_to_f1: [{rpy: [a1, 2 * a2 - a1, a3]}]
    o2_to_f2: [{rz: 0.7}, {ty: cx}]
  arm:
    o1: a_base
    o2: a_tool
    f1: elbow_mark
    f2: flange_mark
    features: {ex: 0.3, ey: 0.0, ez: 0.1, eth: 0.0, eph: 0.0, eps_: 0.0}
    f1_to_f2:
      - {tx: ex}
      - {ty: ey}
      - {tz: ez}
      - {euler_zyx: [eth, eph, eps_]}
outputs:
  du: u
  dw: w
  ang: a1 + a3
  reach_x: ex
constraints:
  - {output: du, equal: 0.0, gain: 1.0}
  - {output: dw, equal: 1.0, gain: 1.0}
  - {output: ang, equal: 0.0, gain: 1.0}
  - {output: reach_x, at_least: 0.2, gain: 1.0, level: 2}
measurements:
  bearing: {expr: u + cx, sigma: 0.001}
