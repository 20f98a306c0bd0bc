# laser_tracing in the acceleration scheme, through extends (the robot file resolves beside
# the spec that names it); one row with gains of its own.
task: laser_acceleration
extends: ../../task_specs/laser_tracing.yaml
control: {scheme: acceleration, bandwidth: 6.0, acceleration_limit: 15.0}
constraints:
  - {output: spot_x, equal: {sine: {amplitude: 0.03, frequency: 0.2}}, kp: 64.0, kd: 16.0}
  - {output: spot_y, equal: 0.0}
  - {output: distance, equal: 0.35, bandwidth: 8.0, damping_ratio: 0.9}
  - {output: tilt_x, equal: 0.0}
  - {output: tilt_y, equal: 0.0}
  - {output: q, equal: nominal, weight: 0.01, level: secondary}
