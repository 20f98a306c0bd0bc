"""What the paper's controller is fed beyond the cell's sensors (``sensors.py``): the
person coordinates, from the laser-scanner people tracker or (labelled) the ground truth, and
camera 2's contour estimate."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from itascc.sim.paper.scene import camera_rig, scan_angles, scan_origin

if TYPE_CHECKING:
    from itascc.sim.paper.loop import Simulation


class GroundTruthPersons:
    """The closest person's true position plus noise, every control cycle (labelled
    ``ground_truth`` in every output; the tracker is the default source)."""

    label = "ground_truth"

    def __init__(self, sim: Simulation) -> None:
        self.rng, self.sigma = sim.rng, sim.noise.person_m
        self._closest = -1
        self.switched = False

    def on_scan(self, t: float, ranges: np.ndarray, anchor: np.ndarray) -> None:
        pass

    def reading(self, persons: np.ndarray, closest: int) -> tuple[np.ndarray, float] | None:
        if closest < 0:
            return None
        self.switched |= self._closest >= 0 and closest != self._closest
        self._closest = closest
        return persons[closest] + self.sigma * self.rng.standard_normal(2), self.sigma


class TrackerPersons:
    """The laser-scanner people tracker (``itascc.tracker``): its background learned from
    scans of the empty cell before the run, updated with each sweep (25 Hz); the closest
    confirmed track to the workpiece is the measurement of the person coordinates, once a
    sweep, with the track's own covariance."""

    label = "tracker"

    def __init__(self, sim: Simulation, empty_scans: np.ndarray) -> None:
        from itascc.tracker import BackgroundModel, PeopleTracker, TrackerConfig

        cfg = sim.scene.config
        bg = BackgroundModel.learn(empty_scans, cfg.scanner_range)
        self.tracker = PeopleTracker(scan_angles(cfg), scan_origin(cfg)[:2], background=bg,
                                     config=TrackerConfig(filter=sim.scenario.tracker_filter),
                                     rng=np.random.default_rng(sim.scenario.seed + 1))
        self._fresh: tuple[np.ndarray, float] | None = None
        self._id: int | None = None
        self.switched = False  # the closest person is another track since the last reading
        self.log: list[tuple[float, int, float, float]] = []  # t, track id, x, y
        self.counts: list[tuple[float, int]] = []
        self.ms: list[float] = []

    def on_scan(self, t: float, ranges: np.ndarray, anchor: np.ndarray) -> None:
        t0 = time.perf_counter()
        tracks = self.tracker.update(t, ranges)
        c = self.tracker.closest(anchor)
        self.ms.append(1e3 * (time.perf_counter() - t0))
        for tr in tracks:
            if tr.confirmed:
                self.log.append((t, tr.id, float(tr.mean[0]), float(tr.mean[1])))
        self.counts.append((t, int(self.tracker.n_estimate)))
        if c is None:
            self._fresh = None
            return
        track_id, xy, cov = c
        self.switched |= self._id is not None and track_id != self._id
        self._id = track_id
        self._fresh = (np.asarray(xy, float), float(np.sqrt(max(cov[0, 0], cov[1, 1], 1e-6))))

    def reading(self, persons: np.ndarray, closest: int) -> tuple[np.ndarray, float] | None:
        r, self._fresh = self._fresh, None  # a sweep is one measurement
        return r


class VisionContour:
    """Camera 2's contour estimator (``itascc.vision``): a frame rendered off screen with the
    camera model (defocus, noise) every ``loop.VISION_EVERY`` cycles, the tangent angle at the
    contact point as z3 with the estimator's own variance, its curvature for the feed-forward.
    The estimator is initialised from a click on the plate (a point 3 cm inside the contact point,
    from the modelled geometry: what a user does in the first image) and again after a loss."""

    def __init__(self, sim: Simulation) -> None:
        from itascc.vision import CameraModel, VisionConfig, VisionContourEstimator
        from itascc.vision.camera import CameraRenderer

        self.sim = sim
        self.cam = CameraModel()
        self.renderer = CameraRenderer(sim.scene.model, self.cam, sim.scene.config.camera2,
                                       seed=sim.scenario.seed + 3)
        self.est = VisionContourEstimator(self.cam, VisionConfig(
            probe_radius=float(sim.spec.constants.get("R", 0.01))))
        self.rig = camera_rig(sim.scene)
        self.need_seed = True
        self.last_ok_t = -np.inf
        # t, ok, theta, var, curvature, true theta (y4), true curvature, ms processing
        self.log: list[tuple[float, ...]] = []
        self.gated: list[int] = []  # per frame whose z3 was given: the estimator gated it (1)

    def frame(self, t: float) -> Any:
        from itascc.vision.geometry import camera_geometry, seed_pixel

        sim = self.sim
        d = sim.data
        T, p, R = camera_geometry(sim.scene.model, d, self.rig)
        # while tracking, the camera model runs on the band the tracker reads (around the
        # knots the plate's motion predicts for this frame)
        img = self.renderer.capture(d, self.est.roi(T))
        t0 = time.perf_counter()
        seed = seed_pixel(self.cam, T, p, R) if self.need_seed else None
        if seed is not None and not self.cam.inside(np.asarray(seed, dtype=float)):
            seed = None  # the modelled plate is out of view: no click to make this frame
        res = self.est.process(img, T, p, R, seed)
        ms = 1e3 * (time.perf_counter() - t0)
        self.need_seed = not res.ok
        if res.ok:
            self.last_ok_t = t
        i, _, R_plate = sim.truth.contact(sim.scene, d)
        self.log.append((t, float(res.ok), res.theta, res.var, res.curvature,
                         sim.truth.y4(sim.scene, d, i, R_plate), float(sim.truth.kap[i]), ms))
        return res

    def close(self) -> None:
        self.renderer.close()
