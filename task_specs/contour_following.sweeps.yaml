# Monte Carlo sweeps of the paper's task (`itascc sweep task_specs/contour_following.yaml
# --sweep NAME`): a base scenario of contour_following.scenarios.yaml, run on randomized
# plants. A distribution is a number or {uniform: [lo, hi]}, {loguniform: [lo, hi]},
# {normal: [mean, sd], clip: [lo, hi]}, {choice: [...]}, {integers: [lo, hi]}.
sweeps:
  experiment1_plants:
    description: Experiment 1's first 25 s (the straight start and the first corner) on
      randomized plants - rounded polygons of 4 to 6 sides, the contact, the front plane,
      the sensors and the persons all drawn - against the paper's targets.
    base: experiment1_segment
    samples: 120
    seed: 17
    plant:
      contour:                                  # a random rounded polygon (edge 0 holds
        sides: {choice: [4, 5, 6]}              # the start; the corners turn 360/sides deg)
        edge: {uniform: [0.22, 0.36]}           # m, each edge but the two that close it
        radius: {uniform: [0.025, 0.10]}        # m, each corner
      mount_stiffness: {uniform: [4000, 6500]}  # N/m, the plant's (the model says 5000)
      friction: {uniform: [0.02, 0.20]}
      front_plane:                              # the plate against the modelled plane
        offset: {uniform: [-0.004, 0.006]}      # m
        tilt_x: {uniform: [-0.02, 0.02]}        # rad
        tilt_y: {uniform: [-0.02, 0.02]}        # rad
    noise:
      force_N: {uniform: [0.2, 1.0]}
      force_bias_N: {normal: [0.0, 0.3]}
      angle_rad: {uniform: [0.01, 0.04]}
      laser_m: {loguniform: [0.0002, 0.002]}
      laser_bias_m: {normal: [0.0, 0.0005]}
      scanner_m: {uniform: [0.005, 0.02]}
    persons:
      standing: {dx: {uniform: [-0.3, 0.3]}, dy: {uniform: [-0.5, 0.5]}}
      walker: {speed: {uniform: [0.8, 2.2]}, delay: {uniform: [-5, 5]}, dx: {uniform: [-0.2, 0.3]}}
    faults:
      - {kind: ft_spike, at: [{uniform: [3, 22]}], duration: 0.004, magnitude: {uniform: [50, 200]}}
      - {kind: laser_dropout, at: [{uniform: [3, 20]}], duration: {uniform: [0.2, 2.0]}}
    criteria:                                   # the paper's targets (README's table)
      force_rms_error_N: {max: 2.0}
      contact_lost_s: {max: 0.0}
      tangential_speed_rms_error_mps: {max: 0.001}
      contour_rms_error_m: {max: 0.001}
      y4_rms_deg: {max: 5.0}
      min_person_distance_m: {min: 3.65}
      max_qdot_over_limit: {max: 1.0}
      faults_unrecovered: {max: 0}
  tiny:
    description: A quick check of the machinery (the tests') - 4 samples of 0.6 s.
    base: short
    samples: 4
    seed: 3
    duration: 0.6
    plant:
      contour: {sides: {choice: [4, 5]}, edge: {uniform: [0.24, 0.34]}, radius: {uniform: [0.03, 0.08]}}
      friction: {uniform: [0.03, 0.1]}
      mount_stiffness: {uniform: [4500, 5500]}
      front_plane: {offset: {uniform: [0.0, 0.004]}}
    noise: {force_N: {uniform: [0.3, 0.7]}, force_bias_N: {normal: [0.0, 0.2]}}
    persons:
      walker: {speed: {uniform: [0.9, 1.1]}}
    faults:
      - {kind: ft_spike, at: [{uniform: [0.2, 0.4]}], magnitude: {uniform: [80, 150]}}
    criteria:                                   # (force and y4 skip the first 2 s)
      contact_lost_s: {max: 0.0}
      contour_rms_error_m: {max: 0.0003}
      max_qdot_over_limit: {max: 1.0}
