"""Ground truth of the paper's cell, for evaluation only (never fed to the controller): the
true contour's geometry, the contact force between probe and plate (MuJoCo's contact
forces), the contact point on the true contour and the probe's true orientation against the
true tangent (y4's true value)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from itascc.sim.paper.scene import Scene


@dataclass
class Truth:
    """Geometry of the true contour, sampled finely once."""

    pts: np.ndarray
    ang: np.ndarray
    kap: np.ndarray
    s: np.ndarray

    @classmethod
    def of(cls, scene: Scene) -> Truth:
        pts, ang, kap = scene.config.contour.sample(0.0005)
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        return cls(pts, ang, kap, s)

    def closest(self, p: np.ndarray) -> int:
        return int(np.argmin(np.sum((self.pts - p) ** 2, axis=1)))

    def contact(self, scene: Scene, data: mujoco.MjData) -> tuple[int, np.ndarray, np.ndarray]:
        """(index of the true contour's sample nearest the probe, the probe tip in the plate
        frame, the plate's rotation)."""
        pos, R = plate_frame(scene, data)
        tip = data.site_xpos[scene.model.site("probe_tip").id]
        p_plate = R.T @ (tip - pos)
        return self.closest(p_plate[:2]), p_plate, R

    def y4(self, scene: Scene, data: mujoco.MjData, i: int, R: np.ndarray) -> float:
        """The probe's x axis in the plate plane against the true tangent at sample i."""
        x_probe = R.T @ data.site_xmat[scene.model.site("probe_tip").id].reshape(3, 3)[:, 0]
        heading = np.arctan2(x_probe[1], x_probe[0])
        return float((heading - self.ang[i] + np.pi) % (2 * np.pi) - np.pi)


def plate_frame(scene: Scene, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """The true plate body's position and rotation."""
    b = scene.model.body("plate").id
    return data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()


def contact_force(scene: Scene, data: mujoco.MjData) -> float:
    m = scene.model
    gp, gl = m.geom("probe").id, m.geom("plate").id
    f = np.zeros(6)
    total = 0.0
    for i in range(data.ncon):
        c = data.contact[i]
        if {c.geom1, c.geom2} == {gp, gl}:
            mujoco.mj_contactForce(m, data, i, f)
            total += f[0]
    return total
