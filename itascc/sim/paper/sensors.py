"""Sensor models: MuJoCo readings -> the task's measurements z, with noise.

- z1, z2 from the 6-axis F/T sensor between robot 2's flange and the probe mount: the force
  across the probe axis, in the probe frame, gives the contact force magnitude (z1) and, being
  along the contour's normal, the tangent angle of the contour relative to the probe (z2:
  theta_a = atan2(F_x, F_y) in the probe frame);
- z3 (camera 2's tangent), from the vision contour estimator (``itascc.vision``) when the
  scenario turns it on and a frame was processed this cycle, absent (NaN) otherwise;
- z4, z5: the closest person's position, from a named source: ``tracker`` (the laser-scanner
  people tracker, ``itascc.tracker``, at the scanner's rate, with its covariance) or
  ``ground_truth`` (MuJoCo's pose plus noise, labelled so in every output);
- z6: the laser rangefinder along its beam (NaN when it sees nothing).
No other measurement reads ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from itascc.sim.paper.scene import Scene

PERSON_SOURCES = ("tracker", "ground_truth")
# what each sensor reading is, by the task's measurement names
ROLES = ("force", "tangent_force", "tangent_camera", "person_x", "person_y", "laser")
DEFAULT_ROLES = {"force": "z1", "tangent_force": "z2", "tangent_camera": "z3",
                 "person_x": "z4", "person_y": "z5", "laser": "z6"}


@dataclass(frozen=True)
class SensorNoise:
    force_N: float = 0.5
    angle_rad: float = 0.02
    laser_m: float = 0.0005
    person_m: float = 0.05
    contact_threshold_N: float = 2.0  # below: no contact, z1 and z2 absent
    # constant biases (the sweeps' plants; zero in the scenarios) and the laser scanner's
    # range noise
    force_bias_N: float = 0.0
    angle_bias_rad: float = 0.0
    laser_bias_m: float = 0.0
    scanner_m: float = 0.01


def probe_force(scene: Scene, data: mujoco.MjData) -> np.ndarray:
    """The force of the plate on the probe, in the probe frame: minus the force the flange
    exerts on the mount (what the F/T sensor reads, in its site frame), after the tool-weight
    compensation every F/T readout does (the weight of mount and probe, rotated into the
    sensor frame)."""
    m = scene.model
    f_site = scene.read(data, "ft_force")
    site, tip = m.site("ft").id, m.site("probe_tip").id
    R_site = data.site_xmat[site].reshape(3, 3)
    R_tip = data.site_xmat[tip].reshape(3, 3)
    weight = m.body_subtreemass[m.body("probe_mount").id] * -m.opt.gravity  # held up, world
    f_site = f_site - R_site.T @ weight
    return -(R_tip.T @ (R_site @ f_site))


class QuantisedEncoders:
    """Joint encoders that read in steps of ``step`` rad, and the loop's reading of them: with
    ``observer``, the integral of the commanded rates kept within half a count of the reading
    (what the count says of q), so that q does not jump by a count from one cycle to the
    next; without, the count itself."""

    def __init__(self) -> None:
        self.q_est: np.ndarray | None = None

    def read(self, q: np.ndarray, step: float, observer: bool, qd_last: np.ndarray | None,
             dt: float) -> np.ndarray:
        q_meas = np.round(q / step) * step
        if not observer:
            self.q_est = None
            return q_meas
        if self.q_est is None or qd_last is None:
            self.q_est = q_meas.copy()
        else:
            self.q_est = np.clip(self.q_est + dt * qd_last, q_meas - step / 2, q_meas + step / 2)
        return self.q_est.copy()

    def off(self) -> None:
        self.q_est = None


def role_index(z_names: list[str], roles: dict[str, str] | None = None) -> dict[str, int]:
    """Position in z of each sensor role (roles absent from the task are not measured)."""
    roles = DEFAULT_ROLES if roles is None else roles
    return {r: z_names.index(n) for r, n in roles.items() if n in z_names}


def measure(scene: Scene, data: mujoco.MjData, person_xy: np.ndarray | None,
            rng: np.random.Generator, noise: SensorNoise, index: dict[str, int],
            n_z: int, force_offset: np.ndarray | None = None,
            tangent_camera: float | None = None,
            force_drift: tuple[float, float] | None = None) -> np.ndarray:
    """z (n_z,) in the task's order, NaN where a sensor has no reading this cycle.
    ``person_xy`` is the person source's reading this cycle (None: none), ``force_offset`` a
    fault's extra F/T reading (probe frame, N), ``tangent_camera`` the vision estimate of z3
    when a new frame was processed this cycle, ``force_drift`` a drifting F/T bias (N, and
    its direction from the measured force, rad)."""
    z = np.full(n_z, np.nan)
    reading: dict[str, float] = {}
    f = probe_force(scene, data)
    if force_offset is not None:
        f = f + force_offset
    if force_drift is not None:
        b, ang = force_drift
        n = float(np.hypot(f[0], f[1]))
        u = f[:2] / n if n > 1e-9 else np.array([0.0, 1.0])
        c, s_ = np.cos(ang), np.sin(ang)
        f = f + b * np.array([c * u[0] - s_ * u[1], s_ * u[0] + c * u[1], 0.0])
    lateral = float(np.hypot(f[0], f[1]))
    # the force is always measured (no contact: about zero, and the estimator learns that the
    # contour is farther than modelled); its direction only in contact
    reading["force"] = lateral + noise.force_N * rng.standard_normal()
    if lateral > noise.contact_threshold_N:
        reading["tangent_force"] = np.arctan2(f[0], f[1]) + noise.angle_rad * rng.standard_normal()
    if person_xy is not None:
        reading["person_x"], reading["person_y"] = person_xy
    if tangent_camera is not None and np.isfinite(tangent_camera):
        reading["tangent_camera"] = tangent_camera
    d = scene.read(data, "laser")[0]
    if d > 0:
        reading["laser"] = d + noise.laser_m * rng.standard_normal()
    for role, bias in (("force", noise.force_bias_N), ("tangent_force", noise.angle_bias_rad),
                       ("laser", noise.laser_bias_m)):
        if bias and role in reading:
            reading[role] += bias
    for role, v in reading.items():
        if role in index:
            z[index[role]] = v
    return z


class DriveMonitor:
    """The cell's watch on its drives: a joint whose reported velocity stays under a quarter
    of its command (of at least ``min_rate``) for ``cycles`` control cycles, away from its
    joint stops, has stopped following it. The controller is then told so (that joint's
    velocity limit near 0, so that the limits in priority hold it and the other joints take
    its share of the rows) for ``hold_s``, after which the joint is commanded again and
    watched anew."""

    def __init__(self, q_lo: np.ndarray, q_hi: np.ndarray, cycles: int = 15,
                 min_rate: float = 0.005, hold_s: float = 0.1, stop_margin: float = 0.01) -> None:
        self.q_lo, self.q_hi = np.asarray(q_lo, float), np.asarray(q_hi, float)
        n = len(self.q_lo)
        self.run = np.zeros(n, dtype=int)
        self.until = np.full(n, -np.inf)
        self.cycles, self.min_rate, self.hold_s = cycles, min_rate, hold_s
        self.stop_margin = stop_margin
        self.events: list[tuple[float, int]] = []  # (t, joint) of each detection

    def update(self, t: float, q: np.ndarray, commanded: np.ndarray,
               measured: np.ndarray) -> np.ndarray:
        """The joints held now (a boolean mask), after this cycle's reading."""
        at_stop = ((q <= self.q_lo + self.stop_margin) & (commanded < 0)) | (
            (q >= self.q_hi - self.stop_margin) & (commanded > 0))
        slow = (np.abs(commanded) >= self.min_rate) & (np.abs(measured) < 0.25 * np.abs(
            commanded)) & (t >= self.until) & ~at_stop
        self.run = np.where(slow, self.run + 1, 0)
        for j in np.flatnonzero(self.run >= self.cycles):
            self.until[j] = t + self.hold_s
            self.run[j] = 0
            self.events.append((t, int(j)))
        return t < self.until
