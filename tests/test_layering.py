"""Dependencies point one way: the simulator uses the vision estimator and the people
tracker, never the reverse."""

from __future__ import annotations

import subprocess
import sys


def test_vision_and_tracker_import_without_the_simulator():
    code = ("import sys, itascc.vision, itascc.vision.estimator, itascc.vision.camera, "
            "itascc.vision.geometry, itascc.tracker\n"
            "sim = sorted(m for m in sys.modules if m.startswith('itascc.sim'))\n"
            "assert not sim, sim\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
