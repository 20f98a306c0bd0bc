# Scenarios of the two-arm carry on the generic plant: a box held between the grippers is a
# free body welded to both (a closed kinematic chain through the carried object, as a rigid
# grasp makes it). The welds' internal force says how well the two arms' motions agree.
scenarios:
  carry:
    description: The box carried sideways along the table profile, kept above 0.45 m.
    duration: 10.0
    solver: qp
    seed: 1
    tolerance: {gap_x: 0.001, gap_y: 0.001, gap_z: 0.001, twist_a: 0.005, twist_b: 0.005,
                twist_c: 0.005, height: 0.002, side: 0.003}
    objects:
      # the box between the grippers: hold's nominal offset of grip_r from grip_l is
      # (hx, hy, hz) = (-0.14, -0.1, 0), its middle is half of that
      - {name: box, at: grip_l, weld_to: grip_r, type: box, size: [0.08, 0.06, 0.03],
         xyz: [-0.07, -0.05, 0.0], rgba: [0.2, 0.5, 0.8, 1]}
  carry_pinv:
    description: The same with the damped pseudo-inverse.
    extends: carry
    solver: pinv
  short:
    description: A few seconds, for the tests.
    extends: carry
    duration: 3.0
