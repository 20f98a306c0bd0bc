# Scenarios of the paper's experiments (Section VII) for `itascc simulate`.
# Persons walk piecewise-linear paths of [t (s), x (m), y (m)] waypoints in the world (robot 1
# at the origin, the people behind it). The walker is the closest person from about s = 0.5 m
# to s = 0.9 m of the contour (t = 50 s to 90 s at 1 cm/s) and would pass 3.55 m from the
# workpiece if robot 1 did not back off: the minimum-distance constraint is active then.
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
      - {name: walker, path: [[0, -2.85, -7.5], [122, -2.85, 5.9]]}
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
