"""User functions for the generic plant's measurement bindings (tests/test_generic_sim.py)."""

from __future__ import annotations

import numpy as np


def laser_height(ctx: dict) -> float:
    """The height of the laser frame's site, read from the plant's data."""
    m, d = ctx["model"], ctx["data"]
    return float(d.site_xpos[m.site("frame:laser").id][2])


def mean_depth(rgb: np.ndarray, depth: np.ndarray, info: dict) -> float:
    """The mean depth of the image (a camera's value through a user function)."""
    assert rgb.shape[:2] == depth.shape and info["K"].shape == (3, 3)
    return float(np.mean(depth))
