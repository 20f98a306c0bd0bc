# Scenarios of the paper's experiments (Section VII) for `itascc simulate`.
# Persons walk piecewise-linear paths of [t (s), x (m), y (m)] waypoints in the world (robot 1
# at the origin, the people behind it). The walker passes within 3.7 m of the workpiece, and is
# the closest person from s = 0.5 m to s = 0.9 m of the contour (t = 50 s to 90 s at 1 cm/s).
scenarios:
  experiment1:
    description: All constraints on; one person standing, two walking.
    duration: 122.0              # one lap of the 1.22 m contour at 1 cm/s
    solver: pinv
    person_source: ground_truth  # until the people tracker exists
    seed: 1
    weights: {}
    persons:
      - {name: standing, path: [[0, -3.5, 0.8]]}
      - {name: walker, path: [[0, -3.0, -7.25], [122, -3.0, 5.56]]}
      - {name: far_walker, path: [[0, -6.5, 4.0], [122, -6.0, -4.0]]}
  experiment2:
    description: Only the contour constraints (the weights of y7 to y10 are zero).
    extends: experiment1
    weights: {y7: 0, y8: 0, y9: 0, y10: 0}
  experiment2_holder_still:
    description: Experiment 2 with robot 1's nominal-position rows weighted 100 times more, so
      that robot 2 alone moves along the contour while robot 1 holds the workpiece.
    extends: experiment2
    weights: {q.robot1: 1.0}
  short:
    description: A few seconds, for the tests.
    extends: experiment1
    duration: 3.0
