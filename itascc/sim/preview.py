"""The preview frames of a simulated run (``run.gif``, the cameras' snapshots).

They are rendered off-screen through Mesa, which rasterises on the CPU. That is the same
processor that runs the simulation, and the preview's wall time counts in its real-time
factor. An overview frame of the paper's cell at 320 x 240 took 121 ms with MuJoCo's default
shadows and reflections, and takes 21 ms without them (one process, in turn). Over the
demo's 120 frames that is 12 s of its 130 to 150 s wall time. The preview has neither. The
vision's own renderer (``itascc.vision.camera``) and the sensors' (``itascc.sim.bindings``)
are left as they are, because the images they render are measurements.
"""

from __future__ import annotations

import mujoco

PREVIEW_SIZE = (240, 320)  # height, width


def preview_renderer(model: mujoco.MjModel) -> mujoco.Renderer:
    """An off-screen renderer for preview frames: shadows and reflections off."""
    renderer = mujoco.Renderer(model, *PREVIEW_SIZE)
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return renderer
