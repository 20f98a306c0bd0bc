# laser_tracing with three priorities (tests of the limits in priority): the spot's position
# above the laser distance and tilt, above the posture.
task: laser_levels
extends: ../../task_specs/laser_tracing.yaml

constraints:
  - {output: spot_x, equal: 0.0, gain: 2.0, level: 1}
  - {output: spot_y, equal: 0.0, gain: 2.0, level: 1}
  - {output: distance, equal: 0.35, gain: 2.0, level: 2}
  - {output: tilt_x, equal: 0.0, gain: 2.0, level: 2}
  - {output: tilt_y, equal: 0.0, gain: 2.0, level: 2}
  - {output: q, equal: nominal, gain: 1.0, weight: 0.01, level: 3}
