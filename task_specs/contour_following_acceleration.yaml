# The paper's task (contour_following.yaml) in the acceleration-based scheme with the robots'
# dynamic models, the paper's future work (Sec. VIII): each constraint row's acceleration
# ydd_d + kd (ydot_d - ydot) + kp (y_d - y) solved for qdd with the same levels, weights and
# inequalities, and the torque tau = M(q) qdd + h(q, qdot) commanded. Every row critically
# damped at one bandwidth (kp = w^2, kd = 2 w): with motors instead of stiff velocity servos,
# the task's own gains are what holds the arms against what the model misses. Everything
# else is the velocity task's.
task: contour_following_acceleration
extends: contour_following.yaml
description: The paper's contour following in the acceleration scheme, torque commands.

control:
  scheme: acceleration
  acceleration_limit: 20.0   # rad/s^2 per joint
  bandwidth: 8.0             # rad/s
  rotor_inertia: 0.05        # kg m^2: the joints' reflected rotor inertia (the cell's armature)
