# The paper's task with its constraints at four priorities (issue 18): the minimum distance to
# the closest person (safety) above the contour following under force control (the contact),
# above camera 1 pointing at the person, above the posture. When the joints' velocity limits
# bind, the pinv gives up the lowest level first (see README, "Limits that respect
# priorities"). The sections given here are merged into the paper task's (extends); the
# constraint list replaces its list.
task: contour_following_safety_first
extends: contour_following.yaml
description: The paper's contour following with safety above contact above camera above posture.

constraints:
  - {output: y7, at_least: 3.7, gain: 1.0, max_rate: 0.2, level: 1}
  - {output: y1, equal: -0.01, gain: 2.0, level: 2}
  - {output: y2, rate: 0.01, level: 2}
  - {output: y3, equal: 0.006, gain: 4.0, level: 2}
  - {output: y4, equal: 0.0, gain: 2.0, level: 2}
  - {output: y5, equal: 0.0, gain: 2.0, level: 2}
  - {output: y6, equal: 0.0, gain: 2.0, level: 2}
  - {output: y8, equal: 0.0, gain: 1.0, max_rate: 1.0, level: 3}
  - {output: y9, equal: 0.0, gain: 1.0, max_rate: 1.0, level: 3}
  - {output: y10, equal: 0.0, gain: 1.0, max_rate: 0.5, level: 3}
  - {output: q, equal: nominal, gain: 0.5, weight: 0.01, level: 4}
