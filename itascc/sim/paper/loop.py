"""`itascc simulate`: the compiled controller and estimator in closed loop with the MuJoCo
plant, at 500 Hz control and 1 kHz physics, with the ground truth logged beside the estimates.

Ground truth (for evaluation only, never fed to the controller): the contact force between
probe and plate (MuJoCo's contact forces), the contact point on the true contour, the true
probe orientation against the true tangent, the persons' true positions.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import itascc
from itascc.errors import SpecError
from itascc.sim.paper.faults import FaultInjector
from itascc.sim.paper.scenario import Scenario, load_scenario
from itascc.sim.paper.scene import (
    Scene,
    SceneConfig,
    build_scene,
    reset,
    scan,
    scan_angles,
    scan_origin,
)
from itascc.sim.paper.sensors import SensorNoise, measure, role_index

log = logging.getLogger(__name__)

CONTROL_DT = 0.002
LOG_EVERY = 5  # log at 100 Hz
SCAN_EVERY = 20  # laser scanner sweeps at 25 Hz
VISION_EVERY = 20  # camera 2 frames at 25 Hz
SETTLE_S = 2.0  # metrics skip the first seconds (contact being established)
PRELOAD_S = 0.3  # before t = 0 the servos hold q_nominal: the probe's mount settles into contact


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


def _plate_frame(scene: Scene, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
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
    camera model (defocus, noise) every VISION_EVERY cycles, the tangent angle at the contact
    point as z3 with the estimator's own variance, its curvature for the feed-forward. The
    estimator is initialised from a click on the plate (a point 3 cm inside the contact point,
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
        self.need_seed = True
        self.last_ok_t = -np.inf
        # t, ok, theta, var, curvature, true theta (y4), true curvature, ms processing
        self.log: list[tuple[float, ...]] = []

    def frame(self, t: float) -> Any:
        from itascc.vision.geometry import camera_geometry, seed_pixel

        sim = self.sim
        d = sim.data
        # while tracking, the camera model runs on the band the tracker reads
        img = self.renderer.capture(d, self.est.roi())
        T, p, R = camera_geometry(sim.scene, d)
        t0 = time.perf_counter()
        res = self.est.process(img, T, p, R,
                               seed_pixel(self.cam, T, p, R) if self.need_seed else None)
        ms = 1e3 * (time.perf_counter() - t0)
        self.need_seed = not res.ok
        if res.ok:
            self.last_ok_t = t
        i, _, R_plate = sim._true_contact()
        self.log.append((t, float(res.ok), res.theta, res.var, res.curvature,
                         sim._true_y4(i, R_plate), float(sim.truth.kap[i]), ms))
        return res

    def close(self) -> None:
        self.renderer.close()


class Simulation:
    def __init__(self, spec_path: Path, scenario: Scenario, generated: Path,
                 config: SceneConfig | None = None) -> None:
        self.spec_path = Path(spec_path)
        self.scenario = scenario
        self.spec = itascc.parse_spec(spec_path)
        self.rng = np.random.default_rng(scenario.seed)
        self.faults = FaultInjector(scenario.faults, CONTROL_DT,
                                    np.random.default_rng(scenario.seed + 2))
        n_persons = len(scenario.persons) + self.faults.n_persons()
        config = config or SceneConfig()
        if config.n_persons < n_persons:
            config = replace(config, n_persons=n_persons)
        self.scene = build_scene(self.spec, config)
        self.task = itascc.load(generated, spec=spec_path)
        self.ctrl = self.task.controller(scenario.solver)
        for name, w in scenario.weights.items():
            self.ctrl.set_weight(name, w)
        self.data = mujoco.MjData(self.scene.model)
        self.truth = Truth.of(self.scene)
        self.noise = SensorNoise()
        self.mocap = [self.scene.model.body(f"person{i}").mocapid[0] for i in range(n_persons)]
        self.z_index = role_index(self.task.names["z"])
        # the minimum distance to the closest person (y7's lower bound)
        self.distance_bound = next((c["lower"] for c in self.task.manifest["constraints"]
                                    if c["output"] == "y7"), None)
        # the uncertainty group the external people tracker feeds
        self.person_group = next((g["name"] for g in self.task.manifest["uncertainty"]
                                  if g["external"]), None)
        self.z3_name = (self.task.names["z"][self.z_index["tangent_camera"]]
                        if "tangent_camera" in self.z_index else None)
        if scenario.vision and self.z3_name is None:
            raise SpecError(f"scenario {scenario.name}: vision is on but the task has no "
                            "camera tangent measurement (z3)")
        self.person_names = {"x": self.task.names["z"][self.z_index["person_x"]],
                             "y": self.task.names["z"][self.z_index["person_y"]]} \
            if {"person_x", "person_y"} <= set(self.z_index) else None

    def persons_at(self, t: float) -> np.ndarray:
        """(k, 2) true positions: the scenario's persons, then those of the faults."""
        scripted = np.array([p.at(t) for p in self.scenario.persons]).reshape(-1, 2)
        return np.vstack([scripted, self.faults.persons(t)])

    def _place_persons(self, persons: np.ndarray) -> None:
        for j, mid in enumerate(self.mocap):
            self.data.mocap_pos[mid] = [persons[j, 0], persons[j, 1], 0.0]

    def _empty_cell_scans(self, n: int = 40) -> np.ndarray:
        """Sweeps of the cell with every person outside it (the tracker's background)."""
        sc, d = self.scene, self.data
        self._place_persons(np.array([[-20.0 - j, 0.0] for j in range(len(self.mocap))]))
        mujoco.mj_kinematics(sc.model, d)
        return np.array([scan(sc, d, self.rng) for _ in range(n)])

    def run(self, progress: bool = False, frames: int = 0) -> dict[str, Any]:
        sc, m, d, task, ctrl = self.scene, self.scene.model, self.data, self.task, self.ctrl
        q0 = task.q_nominal.copy()
        reset(sc, d, q0)
        source = (TrackerPersons(self, self._empty_cell_scans())
                  if self.scenario.person_source == "tracker" else GroundTruthPersons(self))
        vision = VisionContour(self) if self.scenario.vision else None
        for _ in range(int(PRELOAD_S / m.opt.timestep)):  # contact established, as the paper
            mujoco.mj_step(m, d)
        d.time = 0.0
        ctrl.reset(d.qpos[sc.qpos_adr].copy())
        n = int(round(self.scenario.duration / CONTROL_DT))
        sub = int(round(CONTROL_DT / m.opt.timestep))
        contact_1khz: list[bool] = []  # in contact after each physics step
        rec: dict[str, list] = {k: [] for k in (
            "t", "q", "qdot", "y", "y_d", "z", "chi_u", "P_diag", "force_true", "contact_xy",
            "contact_s", "y4_true", "persons", "closest", "dist_true", "dists", "y7_weight",
            "arc")}
        renderer = None
        images = []
        scans, scan_t, scan_persons = [], [], []
        view = mujoco.MjvOption()
        view.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0  # no drawn laser rays in images
        if frames:
            renderer = mujoco.Renderer(m, 240, 320)
        i7 = task.index("y", "y7") if "y7" in task.names["y"] else None
        rel_angles = scan_angles(sc.config) - sc.config.scanner_heading
        force_target = _targets(self)[0]
        # where the curvature fed forward comes from (None: no feed-forward)
        ff = self.scenario.curvature_source if self.scenario.curvature_feedforward else None
        skipped = 0
        t_wall = time.perf_counter()
        for k in range(n):
            t = k * CONTROL_DT
            persons = self.persons_at(t)
            self._place_persons(persons)
            wp = _plate_frame(sc, d)[0][:2]
            dist = np.linalg.norm(persons - wp, axis=1) if len(persons) else np.zeros(0)
            closest = int(np.argmin(dist)) if len(dist) else -1
            if k % SCAN_EVERY == 0:
                mujoco.mj_kinematics(m, d)  # the persons where they are now
                ranges = self.faults.occlude(t, scan(sc, d, self.rng), rel_angles,
                                             sc.config.scanner_range)
                source.on_scan(t, ranges, wp)
                scans.append(ranges)
                scan_t.append(t)
                scan_persons.append(persons.ravel())
            z3 = None
            if k % VISION_EVERY == 0:
                if ff == "ground_truth":
                    ctrl.set_curvature(self.truth.kap[self._true_contact()[0]])  # the oracle
                if vision is not None:
                    # a lost frame gives no z3 and no curvature to feed
                    res = None if self.faults.any("camera_lost", t) else vision.frame(t)
                    ok = res is not None and res.ok
                    if ok:
                        z3 = res.theta
                        ctrl.set_measurement_sigma(self.z3_name, float(np.sqrt(res.var)))
                    if ff == "vision":
                        ctrl.set_curvature(res.curvature if ok else None)
            person = source.reading(persons, closest)
            if person is not None and self.person_names is not None:
                for axis in ("x", "y"):
                    ctrl.set_measurement_sigma(self.person_names[axis], person[1])
                if source.switched and self.person_group:
                    # another person is the closest now: their position, not a jump to gate
                    ctrl.restart_uncertainty(self.person_group, person[0])
                    source.switched = False
            z = measure(sc, d, None if person is None else person[0], self.rng, self.noise,
                        self.z_index, task.dims["n_z"], force_offset=self.faults.force_offset(t),
                        tangent_camera=z3)
            if "laser" in self.z_index and self.faults.any("laser_dropout", t):
                z[self.z_index["laser"]] = np.nan
            q = d.qpos[sc.qpos_adr].copy()
            if self.faults.any("cycle_skip", t):
                qd = d.ctrl[sc.actuators].copy()  # missed deadline: the drives keep the last
                skipped += 1
            else:
                qd = ctrl.step(q, z, t)
            d.ctrl[sc.actuators] = qd
            for _ in range(sub):
                mujoco.mj_step(m, d)
                f_now = contact_force(sc, d)
                contact_1khz.append(f_now > 1.0)
            if self.faults.watching(t):
                self._follow_faults(t, z, persons, closest, dist, abs(f_now - force_target))
            if k % LOG_EVERY == 0:
                self._record(rec, t, q, qd, z, persons, closest, dist, i7)
            if renderer is not None and k % max(n // frames, 1) == 0:
                renderer.update_scene(d, camera="overview", scene_option=view)
                images.append(renderer.render().copy())
            if progress and k % max(n // 50, 1) == 0:
                bar = "#" * int(50 * k / n)
                sys.stderr.write(f"\r[{bar:<50}] {t:6.1f}/{self.scenario.duration:.0f} s")
                sys.stderr.flush()
        wall = time.perf_counter() - t_wall
        if progress:
            sys.stderr.write("\n")
        out = {k: np.array(v) for k, v in rec.items()}
        out["wall_s"] = wall
        out["contact_1khz"] = np.array(contact_1khz)
        out["physics_dt"] = m.opt.timestep
        out["images"] = images
        out["trail"] = ctrl.contour()
        out["scans"] = {"t": np.array(scan_t), "ranges": np.array(scans),
                        "persons_true": np.array(scan_persons)}
        out["faults"] = self.faults.report()
        out["cycles_skipped"] = skipped
        out["vision"] = None
        if vision is not None:
            vision.close()
            out["vision"] = np.array(vision.log).reshape(-1, 8)
        out["tracker"] = None
        if isinstance(source, TrackerPersons):
            out["tracker"] = {"tracks": np.array(source.log).reshape(-1, 4),
                              "counts": np.array(source.counts).reshape(-1, 2),
                              "switches": list(source.tracker.switches),
                              "ms_per_scan": np.array(source.ms)}
        out["cameras"] = {}
        if renderer is not None:  # what cameras 1 and 2 see at the end of the run
            for cam in (sc.config.camera1, sc.config.camera2):
                renderer.update_scene(d, camera=cam, scene_option=view)
                out["cameras"][cam] = renderer.render().copy()
            renderer.close()
        return out

    def _follow_faults(self, t, z, persons, closest, dist, force_err) -> None:
        """This cycle's figures for the recovery of the faults (only while one is followed)."""
        est = self.ctrl.estimate()
        zi = self.z_index
        state: dict[str, Any] = {"force_err": force_err}
        used = est["used"]
        if "laser" in zi:
            state["laser_used"] = used[zi["laser"]] == 1
        if "force" in zi:
            state["z1_gated"] = used[zi["force"]] == 2
        if "tangent_camera" in zi:
            state["vision_ok"] = bool(np.isfinite(z[zi["tangent_camera"]]))
        if closest >= 0:
            ix = self.task.index("chi_u", "x_p")
            state["person_err"] = float(np.linalg.norm(est["chi_u"][ix:ix + 2]
                                                       - persons[closest]))
            state["person_dist"] = float(dist[closest])
            if self.distance_bound is not None:
                state["person_dist_ok"] = dist[closest] >= self.distance_bound - 0.05
        self.faults.follow(t, state)

    def _true_contact(self) -> tuple[int, np.ndarray, np.ndarray]:
        """(index of the true contour's sample nearest the probe, the probe tip in the plate
        frame, the plate's rotation)."""
        sc, d = self.scene, self.data
        pos, R = _plate_frame(sc, d)
        tip = d.site_xpos[sc.model.site("probe_tip").id]
        p_plate = R.T @ (tip - pos)
        return self.truth.closest(p_plate[:2]), p_plate, R

    def _true_y4(self, i: int, R: np.ndarray) -> float:
        """The probe's x axis in the plate plane against the true tangent at sample i."""
        sc, d = self.scene, self.data
        x_probe = R.T @ d.site_xmat[sc.model.site("probe_tip").id].reshape(3, 3)[:, 0]
        heading = np.arctan2(x_probe[1], x_probe[0])
        return float((heading - self.truth.ang[i] + np.pi) % (2 * np.pi) - np.pi)

    def _record(self, rec, t, q, qd, z, persons, closest, dist, i7) -> None:
        sc, d, ctrl = self.scene, self.data, self.ctrl
        diag = ctrl.diagnostics()
        est = ctrl.estimate()
        i, p_plate, R = self._true_contact()
        y4 = self._true_y4(i, R)  # y4's true value
        rec["t"].append(t)
        rec["q"].append(q)
        rec["qdot"].append(qd)
        rec["y"].append(diag["y"])
        rec["y_d"].append(diag["y_d"])
        rec["z"].append(z)
        rec["chi_u"].append(est["chi_u"])
        rec["P_diag"].append(np.diag(est["P"]))
        rec["force_true"].append(contact_force(sc, d))
        # the arc length of the contact point, between the contour's samples along the tangent
        tangent = np.array([np.cos(self.truth.ang[i]), np.sin(self.truth.ang[i])])
        rec["contact_xy"].append(self.truth.pts[i])
        along = float(tangent @ (p_plate[:2] - self.truth.pts[i]))
        rec["contact_s"].append(self.truth.s[i] + along)
        rec["y4_true"].append(y4)
        rec["persons"].append(persons.ravel())
        rec["closest"].append(closest)
        rec["dist_true"].append(dist[closest] if closest >= 0 else np.nan)
        rec["dists"].append(dist)
        rec["y7_weight"].append(diag["weight_used"][i7] if i7 is not None else 0.0)
        rec["arc"].append(est["s_total"][0] if len(est["s_total"]) else 0.0)


def _targets(sim: Simulation) -> tuple[float, float]:
    """The force the task asks for (K times y3's target) and y2's rate."""
    cons = {c["output"]: c for c in sim.task.manifest["constraints"]}
    K = float(sim.spec.constants.get("K", 5000.0))
    return K * cons["y3"]["profile"]["params"][0], cons["y2"]["profile"]["params"][0]


def _separations(contact: np.ndarray, dt: float, min_s: float = 0.02) -> tuple[float, int]:
    """(time in separations lasting min_s or more, number of shorter ones), from t = 0."""
    runs, run = [], 0
    for c in contact:
        if not c:
            run += 1
        elif run:
            runs.append(run)
            run = 0
    if run:
        runs.append(run)
    n_min = int(np.ceil(min_s / dt))
    return float(sum(r for r in runs if r >= n_min) * dt), int(sum(1 for r in runs if r < n_min))


TIE_M = 0.02  # m: persons whose true distances differ by less are equally the closest


def _tie_error(est: np.ndarray, persons: np.ndarray, dists: np.ndarray) -> np.ndarray:
    """(T,) distance of the estimate to the nearest of the persons that are, to TIE_M, the
    closest at each instant."""
    dists = np.asarray(dists, dtype=float).reshape(len(est), -1)
    if dists.shape[1] == 0:
        return np.full(len(est), np.nan)
    tie = dists <= np.min(dists, axis=1, keepdims=True) + TIE_M
    e = np.linalg.norm(persons - est[:, None, :], axis=2)
    return np.min(np.where(tie, e, np.inf), axis=1)


def summarize(sim: Simulation, out: dict[str, Any]) -> dict[str, Any]:
    """The figures of a run. Contact metrics (force, speed, y4) skip the first SETTLE_S;
    contact loss is counted at the physics rate from t = 0; the rest cover the whole run."""
    t = out["t"]
    late = t >= SETTLE_S
    f = out["force_true"]
    task = sim.task
    force_target, speed_target = _targets(sim)
    perim = float(sim.truth.s[-1] + np.linalg.norm(sim.truth.pts[0] - sim.truth.pts[-1]))
    s_true = np.unwrap(out["contact_s"] * 2 * np.pi / perim) * perim / (2 * np.pi)
    # signed speed of the contact point along the true contour, over 0.1 s windows
    w = max(int(round(0.1 / (t[1] - t[0]))), 1) if len(t) > 1 else 1
    speed = (s_true[w:] - s_true[:-w]) / (t[w:] - t[:-w]) if len(t) > w else np.zeros(0)
    speed_late = speed[t[:-w] >= SETTLE_S] if len(speed) else speed
    trail = out["trail"]
    contour_err = np.array([sim.scene.config.contour.distance(np.array([x, y]))
                            for x, y in zip(trail["x"], trail["y"])]) if len(trail["x"]) else \
        np.zeros(1)
    ix = task.index("chi_u", "x_p")
    persons = out["persons"].reshape(len(t), -1, 2)
    closest_xy = persons[np.arange(len(t)), out["closest"]]
    est_xy = out["chi_u"][:, ix:ix + 2]
    cons = {c["output"]: c for c in task.manifest["constraints"]}
    y7 = cons["y7"]
    bound = y7["lower"]
    constraint_on = sim.scenario.weights.get("y7", y7["weight"]) > 0  # for the whole run
    # y8, y9 with the true person position: the head's offset in camera 1's image plane
    centering = []
    u_true = task.chi_u0.copy()
    for j in range(0, len(t), 10):
        u_true[ix:ix + 2] = closest_xy[j]
        y = task.outputs(out["q"][j], u_true)
        centering.append(np.hypot(y[task.index("y", "y8")], y[task.index("y", "y9")]))
    lost, bounces = _separations(out["contact_1khz"], out["physics_dt"])
    K = float(sim.spec.constants.get("K", 5000.0))
    force_rms = float(np.sqrt(np.mean((f[late] - force_target) ** 2))) if late.any() else None
    dt_log = t[1] - t[0] if len(t) > 1 else 0.0
    return {
        "scenario": sim.scenario.name,
        "solver": sim.scenario.solver,
        "duration_s": float(sim.scenario.duration),
        "force_target_N": force_target,
        "force_rms_error_N": force_rms,
        "contact_lost_s": lost,
        "contact_bounces": bounces,
        "tangential_speed_rms_error_mps": float(np.sqrt(np.mean((speed_late - speed_target)
                                                                ** 2)))
        if len(speed_late) else None,
        "y4_rms_deg": float(np.degrees(np.sqrt(np.mean(out["y4_true"][late] ** 2))))
        if late.any() else None,
        "contour_rms_error_m": float(np.sqrt(np.mean(contour_err ** 2))),
        "min_person_distance_m": float(np.nanmin(out["dist_true"])),
        "person_distance_violation_s": float(np.sum(out["dist_true"] < bound) * dt_log)
        if constraint_on else 0.0,
        "person_distance_constraint": bool(constraint_on),
        "image_centering_rms_m": float(np.sqrt(np.mean(np.square(centering)))),
        "arc_length_m": float(out["arc"][-1]),
        "person_source": sim.scenario.person_source,
        # where the true closest person changes (arc length s, m)
        "true_closest_switches_s": [round(float(out["arc"][j]), 3) for j in
                                    np.flatnonzero(np.diff(out["closest"]) != 0) + 1],
        "closest_person_rms_error_m": float(np.sqrt(np.mean(np.sum(
            (est_xy - closest_xy) ** 2, axis=1)))),
        # where two persons are equally close (true distances within TIE_M, below what the
        # scanner resolves) the estimate counts against the nearer of the two
        "closest_person_rms_error_tie_m": float(np.sqrt(np.mean(_tie_error(
            est_xy, persons, out["dists"]) ** 2))),
        # the indentation error is the force error over the contact stiffness (y3 = F / K)
        "y3_rms_error_mm": 1e3 * force_rms / K if force_rms is not None else None,
        "curvature_feedforward": (sim.scenario.curvature_source
                                  if sim.scenario.curvature_feedforward else False),
        "faults": out.get("faults", []),
        "cycles_skipped": out.get("cycles_skipped", 0),
        "realtime_factor": float(sim.scenario.duration / out["wall_s"]),
        "max_abs_qdot": float(np.max(np.abs(out["qdot"]))),
        "max_qdot_over_limit": float(np.max(np.abs(out["qdot"]) / sim.ctrl.v_max)),
        "all_commands_finite": bool(np.all(np.isfinite(out["qdot"]))),
        **_tracker_summary(sim, out),
        **_vision_summary(out),
    }


def _vision_summary(out: dict[str, Any]) -> dict[str, Any]:
    v = out.get("vision")
    if v is None:
        return {}
    t, ok = v[:, 0], v[:, 1] > 0
    late = ok & (t >= SETTLE_S)
    e = (v[late, 2] - v[late, 5] + np.pi) % (2 * np.pi) - np.pi
    ek = v[late, 4] - v[late, 6]
    return {"vision_frames": int(len(v)),
            "vision_lost_fraction": float(1 - ok.mean()) if len(v) else None,
            "vision_tangent_rms_error_deg": float(np.degrees(np.sqrt(np.mean(e ** 2))))
            if len(e) else None,
            "vision_curvature_rms_error_per_m": float(np.sqrt(np.mean(ek ** 2)))
            if len(ek) else None,
            "vision_ms_per_frame": float(np.mean(v[:, 7])) if len(v) else None}


def _tracker_summary(sim: Simulation, out: dict[str, Any]) -> dict[str, Any]:
    tr = out.get("tracker")
    if not tr:
        return {}
    ms = tr["ms_per_scan"]
    return {"tracker_filter": sim.scenario.tracker_filter,
            # closest-person switches: t, arc length s, old and new track
            "tracker_switches": [[round(float(t), 3),
                                  round(float(np.interp(t, out["t"], out["arc"])), 3),
                                  None if a is None else int(a), None if b is None else int(b)]
                                 for t, a, b in tr["switches"]],
            "tracker_ms_per_scan_mean": float(np.mean(ms)) if len(ms) else None,
            "tracker_ms_per_scan_max": float(np.max(ms)) if len(ms) else None}


def write_outputs(sim: Simulation, out: dict[str, Any], summary: dict[str, Any],
                  out_dir: Path) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task = sim.task
    cols, blocks = ["t"], [out["t"][:, None]]
    for key, names in (("q", task.names["q"]), ("qdot", [f"qdot.{n}" for n in task.names["q"]]),
                       ("y", [f"y_hat.{n}" for n in task.names["y"]]),
                       ("y_d", [f"y_d.{n}" for n in task.names["y"]]),
                       ("z", [f"z.{n}" for n in task.names["z"]]),
                       ("chi_u", [f"chi_u.{n}" for n in task.names["chi_u"]]),
                       ("P_diag", [f"P.{i}" for i in range(out["P_diag"].shape[1])])):
        cols += names
        blocks.append(out[key])
    cols += ["true.force_N", "true.contact_x", "true.contact_y", "true.contact_s", "true.y4"]
    blocks += [out["force_true"][:, None], out["contact_xy"], out["contact_s"][:, None],
               out["y4_true"][:, None]]
    for name in [p.name for p in sim.scenario.persons] + [
            f"fault_person{i}" for i in range(sim.faults.n_persons())]:
        cols += [f"true.{name}.x", f"true.{name}.y"]
    blocks.append(out["persons"])
    cols += ["true.closest_person", "true.closest_distance_m"]
    blocks += [out["closest"][:, None], out["dist_true"][:, None]]
    table = np.hstack([np.asarray(b, float).reshape(len(out["t"]), -1) for b in blocks])
    files = [out_dir / "log.csv", out_dir / "summary.json"]
    header = ",".join(cols) + f"\n# person_source: {sim.scenario.person_source}"
    np.savetxt(files[0], table, delimiter=",", header=header, comments="", fmt="%.9g")
    from itascc.sim.paper.plots import plot_all

    files += plot_all(sim, out, out_dir)
    sc = out["scans"]
    cfg = sim.scene.config
    np.savez_compressed(out_dir / "scans.npz", t=sc["t"], ranges=sc["ranges"],
                        persons_true=sc["persons_true"], angles=scan_angles(cfg),
                        scanner_pos=np.array(cfg.scanner_pos), range_max=cfg.scanner_range)
    files.append(out_dir / "scans.npz")
    tr = out.get("tracker")
    if tr is not None:  # the people tracker's confirmed tracks, a row a track and sweep
        files.append(out_dir / "tracks.csv")
        np.savetxt(files[-1], tr["tracks"], delimiter=",", header="t,track,x,y", comments="",
                   fmt=["%.3f", "%d", "%.4f", "%.4f"])
    from PIL import Image

    for cam, img in out["cameras"].items():
        files.append(out_dir / f"{cam}.png")
        Image.fromarray(img).save(files[-1])
    if out["images"]:
        imgs = [Image.fromarray(a) for a in out["images"]]
        gif = out_dir / "run.gif"
        imgs[0].save(gif, save_all=True, append_images=imgs[1:], duration=100, loop=0)
        files.append(gif)
    return files


def simulate(spec_path: str | Path, scenario: str, out_dir: str | Path,
             generated: str | Path | None = None, progress: bool = False,
             frames: int = 120) -> dict[str, Any]:
    spec_path = Path(spec_path)
    spec = itascc.parse_spec(spec_path)
    gen = Path(generated) if generated else Path("generated") / spec.name
    if not (gen / "manifest.json").exists():
        itascc.compile(spec_path, gen.parent)
    sim = Simulation(spec_path, load_scenario(spec_path, scenario), gen)
    out = sim.run(progress=progress, frames=frames)
    summary = summarize(sim, out)
    summary["files"] = [str(p) for p in write_outputs(sim, out, summary, Path(out_dir))]
    (Path(out_dir) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
