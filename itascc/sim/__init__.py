"""MuJoCo plants: ``itascc.sim.paper`` is the paper's contour-following cell, built from the
task's own robot files."""
