# Scenarios of the Panda figure task on the generic plant (itascc.sim.plant): the table is a
# box at the loop's true object spot.o1 (the modelled table moved by the true h, alpha,
# beta), the laser distance a MuJoCo rangefinder at the laser frame, along its -z.
scenarios:
  trace:
    description: Two laps of the figure eight on a table 15 mm higher and tilted.
    duration: 20.0
    solver: pinv
    seed: 3
    uncertainty: {h_u: 0.015, alpha_u: 0.04, beta_u: -0.03}
    tolerance: {spot_x: 0.002, spot_y: 0.002, distance: 0.001, tilt_x: 0.01, tilt_y: 0.01}
    objects:
      - {name: table, at: spot.o1, type: box, size: [0.3, 0.3, 0.01], xyz: [0, 0, -0.01],
         rgba: [0.75, 0.62, 0.45, 1]}
    measurements:
      laser_distance: {sensor: rangefinder, frame: laser, axis: -z}
  trace_qp:
    description: The same with the prioritized QP.
    extends: trace
    solver: qp
  short:
    description: A few seconds, for the tests.
    extends: trace
    duration: 4.0
