# The paper's task with the contact above safety (issue 18's comparison of orderings): the
# contour following under force control above the minimum distance to the closest person,
# above camera 1, above the posture. The constraint list replaces the paper task's.
task: contour_following_contact_first
extends: contour_following.yaml
description: The paper's contour following with contact above safety above camera above posture.

constraints:
  - {output: y1, equal: -0.01, gain: 2.0, level: 1}
  - {output: y2, rate: 0.01, level: 1}
  - {output: y3, equal: 0.006, gain: 4.0, level: 1}
  - {output: y4, equal: 0.0, gain: 2.0, level: 1}
  - {output: y5, equal: 0.0, gain: 2.0, level: 1}
  - {output: y6, equal: 0.0, gain: 2.0, level: 1}
  - {output: y7, at_least: 3.7, gain: 1.0, max_rate: 0.2, level: 2}
  - {output: y8, equal: 0.0, gain: 1.0, max_rate: 1.0, level: 3}
  - {output: y9, equal: 0.0, gain: 1.0, max_rate: 1.0, level: 3}
  - {output: y10, equal: 0.0, gain: 1.0, max_rate: 0.5, level: 3}
  - {output: q, equal: nominal, gain: 0.5, weight: 0.01, level: 4}
