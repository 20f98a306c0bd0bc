# Scenarios of the paper's experiments (Section VII) for `itascc simulate`.
# Persons walk piecewise-linear paths of [t (s), x (m), y (m)] waypoints in the world (robot 1
# at the origin, the people behind it). The walker is the closest person from about s = 0.5 m
# to s = 0.9 m of the contour (t = 50 s to 90 s at 1 cm/s) and would pass 3.55 m from the
# workpiece if robot 1 did not back off: the minimum-distance constraint is active then.
scenarios:
  experiment1:
    cell: contour_plate          # the paper's cell (itascc.sim.paper); extends inherits it
    description: All constraints on; one person standing, two walking.
    duration: 122.0              # one lap of the 1.22 m contour at 1 cm/s
    solver: pinv
    person_source: tracker       # the laser-scanner people tracker (ground_truth: labelled)
    vision: true                 # z3: camera 2's contour estimator
    seed: 1
    # robot 1's nominal-position rows weighted 100 times more than robot 2's: the holder
    # moves only for its own constraints (the person, camera 1) and leaves the contour motion
    # to robot 2 (with equal weights the minimum-norm solution shares it, and the holder's
    # motion makes the contact bounce; the paper does not say how it weighted these rows)
    weights: {q.robot1: 1.0}
    persons:
      - {name: standing, path: [[0, -3.5, 0.8]]}
      # the walker strides (0.5 m/s) past the two moments where it is as far as the standing
      # person (t = 47 s and 88 s) and strolls (0.05 m/s) past the workpiece in between: the
      # closest person switches crisply, not back and forth within a centimetre for seconds
      - {name: walker, path: [[0, -2.85, -7.5], [44, -2.85, -3.82], [50, -2.85, -0.82],
                              [85, -2.85, 0.92], [91, -2.85, 3.92], [122, -2.85, 5.9]]}
      - {name: far_walker, path: [[0, -6.5, 4.0], [122, -6.0, -4.0]]}
  experiment2:
    description: Only the contour constraints (the weights of y7 to y10 are zero).
    extends: experiment1
    weights: {y7: 0, y8: 0, y9: 0, y10: 0}
  short:
    description: A few seconds, for the tests.
    extends: experiment1
    duration: 3.0
  experiment1_feedforward:
    description: Experiment 1 with the contour's curvature, estimated by the vision estimator
      from camera 2, fed forward to the tangent angle (the paper's suggestion).
    extends: experiment1
    curvature_feedforward: true
  experiment1_faults:
    description: Experiment 1 with every fault on - F/T spikes, laser dropouts, the scanner
      partly blocked, a person appearing too close, camera frames lost, missed control cycles,
      a drifting F/T bias, camera frames 40 ms late, a stuck joint, 14-bit encoders, the
      closest person hidden, bursts of missed cycles.
    extends: experiment1
    faults:
      - {kind: ft_spike, at: [8.3, 33.1, 71.7], duration: 0.004, magnitude: 150}
      - {kind: laser_dropout, at: [15.0, 62.0], duration: 1.5}
      - {kind: scanner_occlusion, at: [25.0, 80.0], duration: 2.0, from_deg: -40, to_deg: 20}
      - {kind: person_appears, at: [100.0], duration: 12.0, xy: [-2.6, -0.6]}   # 3.3 m away
      - {kind: camera_lost, at: [42.0, 90.0], duration: 1.0}
      - {kind: cycle_skip, at: [20.0, 55.0, 110.0], duration: 0.01}
      - {kind: encoder_quantisation, at: [3.0], duration: 4.0, counts_per_rev: 16384}
      # 40 ms late (two frames) through the first corner (0.16-0.21 m of arc)
      - {kind: camera_delay, at: [16.5], duration: 3.0, delay: 0.04}
      # a gauge warming up: 0.2 N/s for 8 s (1.6 N), then re-zeroed
      - {kind: ft_drift, at: [44.0], duration: 8.0, rate: 0.2}
      - {kind: joint_stuck, at: [66.0], duration: 0.5, joint: robot2.shoulder_lift_joint}
      # the walker (the closest person from 50 s to 90 s) behind someone for 4 s
      - {kind: person_hidden, at: [74.0], duration: 4.0, person: walker}
      - {kind: cycle_burst, at: [85.0], duration: 0.1, missed: 1.0}      # 50 cycles in a row
      - {kind: cycle_burst, at: [95.0], duration: 0.5, missed: 0.3}      # an overloaded CPU
  short_faults:
    description: A few seconds with faults, for the tests.
    extends: short
    faults:
      - {kind: ft_spike, at: [0.8], duration: 0.004, magnitude: 150}
      - {kind: laser_dropout, at: [1.0], duration: 0.6}
      - {kind: cycle_skip, at: [2.0], duration: 0.01}
      - {kind: camera_lost, at: [1.5], duration: 0.4}
  experiment1_feedforward_oracle:
    description: Experiment 1 with the true curvature fed forward (labelled ground_truth; an
      upper bound for the vision estimator's curvature).
    extends: experiment1
    curvature_feedforward: true
    curvature_source: ground_truth
  experiment2_feedforward:
    description: Experiment 2 with the curvature feed-forward.
    extends: experiment2
    curvature_feedforward: true
  experiment1_segment:
    description: The first 25 s of experiment 1 (a fifth of the lap - the straight start and
      the first corner, 3 cm radius at 0.16 to 0.21 m of arc), the base of the sweeps of
      contour_following.sweeps.yaml (a whole lap costs about 100 s of CPU).
    extends: experiment1
    duration: 25.0
  # The acceleration-based scheme with the robots' dynamic models (the paper's future work):
  # the task of contour_following_acceleration.yaml (this one in the acceleration scheme) on
  # the same cell with motors at the joints instead of velocity servos.
  experiment1_acceleration:
    description: Experiment 1 in the acceleration scheme, torque commands on motors.
    extends: experiment1
    task_spec: contour_following_acceleration.yaml
  experiment2_acceleration:
    description: Experiment 2 in the acceleration scheme, torque commands on motors.
    extends: experiment2
    task_spec: contour_following_acceleration.yaml
  short_acceleration:
    description: A few seconds of the acceleration scheme, for the tests.
    extends: experiment1_acceleration
    duration: 3.0
  short_faults_more:
    description: The faults of issue 18 with the parameters of the tests (tests/test_faults.py
      runs them one at a time on short, where they would otherwise overlap) - a drifting F/T
      bias, camera frames 40 ms late, a stuck joint, 14-bit encoders, a hidden person, a
      burst of missed cycles.
    extends: short
    faults:
      - {kind: ft_drift, at: [0.5], duration: 1.5, rate: 1.0}
      - {kind: camera_delay, at: [0.4], duration: 2.0, delay: 0.04}
      - {kind: joint_stuck, at: [1.0], duration: 0.5, joint: robot2.shoulder_lift_joint}
      - {kind: encoder_quantisation, at: [0.3], duration: 2.5, counts_per_rev: 16384}
      - {kind: person_hidden, at: [0.6], duration: 1.5, person: standing}
      - {kind: cycle_burst, at: [2.2], duration: 0.1, missed: 1.0}
  # The priorities (issue 18): experiment1_faults on the same task with its constraints at
  # four levels, safety (y7) above the contact above camera 1 above the posture, and with the
  # contact above safety (the paper's task has them all at one level above the posture).
  experiment1_faults_safety_first:
    description: experiment1_faults, safety above contact above camera above posture.
    extends: experiment1_faults
    task_spec: contour_following_safety_first.yaml
  experiment1_faults_contact_first:
    description: experiment1_faults, contact above safety above camera above posture.
    extends: experiment1_faults
    task_spec: contour_following_contact_first.yaml
