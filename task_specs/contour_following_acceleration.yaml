# The paper's task (contour_following.yaml) in the acceleration-based scheme with the robots'
# dynamic models, the paper's future work (Sec. VIII): each constraint row's acceleration
# ydd_d + kd (ydot_d - ydot) + kp (y_d - y) solved for qdd with the same levels, weights and
# inequalities, and the torque tau = M(q) qdd + h(q, qdot) commanded. Each row critically
# damped at a bandwidth (kp = w^2, kd = 2 w): with motors instead of stiff velocity servos,
# the task's own gains are what holds the arms against what the model misses. The sections
# given here are merged into the velocity task's (extends).
task: contour_following_acceleration
extends: contour_following.yaml
description: The paper's contour following in the acceleration scheme, torque commands.

control:
  scheme: acceleration
  acceleration_limit: 20.0   # rad/s^2 per joint
  bandwidth: 8.0             # rad/s, the contact rows
  rotor_inertia: 0.05        # kg m^2: the joints' reflected rotor inertia (the cell's armature)

constraints:                 # the velocity task's, at acceleration level
  - {output: y1, equal: -0.01}
  - {output: y2, rate: 0.01}
  - {output: y3, equal: 0.006}
  - {output: y4, equal: 0.0}
  - {output: y5, equal: 0.0}
  - {output: y6, equal: 0.0}
  # the person's rows softer: at 8 rad/s, robot 1 swinging camera 1 to the next closest
  # person (t = 88 s) shakes the plate out of contact; with the bounded rates of the velocity
  # task (0.2 m/s back off, 1 m/s camera slew)
  - {output: y7, at_least: 3.7, bandwidth: 4.0, max_rate: 0.2}
  - {output: y8, equal: 0.0, bandwidth: 2.0, max_rate: 1.0}
  - {output: y9, equal: 0.0, bandwidth: 2.0, max_rate: 1.0}
  - {output: y10, equal: 0.0, bandwidth: 2.0, max_rate: 0.5}
  - {output: q, equal: nominal, bandwidth: 4.0, weight: 0.01, level: secondary}
