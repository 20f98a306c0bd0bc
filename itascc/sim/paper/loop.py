"""The paper's cell in closed loop: the compiled controller and estimator with the MuJoCo
plant, at 500 Hz control and 1 kHz physics, with the ground truth (``truth.py``) logged beside
the estimates.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import itascc
from itascc.errors import SpecError
from itascc.sim.paper.faults import FaultInjector
from itascc.sim.paper.metrics import targets
from itascc.sim.paper.scenario import Scenario
from itascc.sim.paper.scene import SceneConfig, build_scene, const_pose, reset, scan, scan_angles
from itascc.sim.paper.sensors import (
    DriveMonitor,
    QuantisedEncoders,
    SensorNoise,
    measure,
    role_index,
)
from itascc.sim.paper.sources import GroundTruthPersons, TrackerPersons, VisionContour
from itascc.sim.paper.truth import Truth, contact_force, plate_frame
from itascc.sim.preview import preview_renderer
from itascc.sim.progress import progress_bar

log = logging.getLogger(__name__)

CONTROL_DT = 0.002
LOG_EVERY = 5  # log at 100 Hz
SCAN_EVERY = 20  # laser scanner sweeps at 25 Hz
VISION_EVERY = 20  # camera 2 frames at 25 Hz
PRELOAD_S = 0.3  # before t = 0 the servos hold q_nominal: the probe's mount settles into contact
PRELOAD_KP, PRELOAD_KD = 4000.0, 200.0  # torque mode: the joints' hold before t = 0


def _contact_point(o: np.ndarray, F: np.ndarray, T: np.ndarray, tip: np.ndarray,
                   axis: np.ndarray, min_force: float = 2.0) -> np.ndarray:
    """Where the contact force acts on the probe, from the F/T reading alone (intrinsic
    contact sensing, Bicchi et al. 1993): the force F's line of action (T = (r - o) x F about
    the sensor at o) meets the probe's axis (through tip, along axis) at the point of the axis
    nearest to it. Below min_force, the tip."""
    f2 = float(F @ F)
    if f2 < min_force ** 2:
        return tip
    p0 = o + np.cross(F, T) / f2  # a point of the line of action; its direction is F
    u, v, w0 = axis, F / np.sqrt(f2), tip - p0
    b = float(u @ v)
    den = 1.0 - b * b
    if den < 1e-9:  # the force along the axis: no unique point
        return tip
    sa = (b * float(v @ w0) - float(u @ w0)) / den
    return tip + sa * u


class Simulation:
    def __init__(self, spec_path: Path, scenario: Scenario, generated: Path,
                 config: SceneConfig | None = None, noise: SensorNoise | None = None) -> None:
        self.spec_path = Path(spec_path)
        self.scenario = scenario
        self.spec = itascc.parse_spec(spec_path)
        self.rng = np.random.default_rng(scenario.seed)
        self.faults = FaultInjector(scenario.faults, CONTROL_DT,
                                    np.random.default_rng(scenario.seed + 2))
        n_persons = len(scenario.persons) + self.faults.n_persons()
        self.task = itascc.load(generated, spec=spec_path)
        # the acceleration scheme: torques from q and qdot, on motors
        self.acceleration = self.task.manifest["control"].get("scheme") == "acceleration"
        config = config or SceneConfig(actuation="torque" if self.acceleration else "velocity")
        if config.n_persons < n_persons:
            config = replace(config, n_persons=n_persons)
        self.scene = build_scene(self.spec, config)
        # the acceleration scheme's wrenches act on the links of the plate and the probe
        self.wrench_links = (const_pose(self.spec, config.workpiece)[0],
                             const_pose(self.spec, config.probe)[0])
        self.ctrl = self.task.controller(scenario.solver)
        for name, w in scenario.weights.items():
            self.ctrl.set_weight(name, w)
        self.data = mujoco.MjData(self.scene.model)
        self.truth = Truth.of(self.scene)
        self.noise = noise or SensorNoise()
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
        self._check_faults()

    def _check_faults(self) -> None:
        """The faults' names against the task and the scenario: the joints that stick, the
        persons the scanner does not see."""
        q_names = self.task.names["q"]
        persons = [p.name for p in self.scenario.persons]
        for f in self.scenario.faults:
            if f.kind == "joint_stuck" and f.params["joint"] not in q_names:
                raise SpecError(f"joint_stuck: unknown joint '{f.params['joint']}'",
                                location=f.loc, value=f.params["joint"], choices=q_names)
            if f.kind == "person_hidden" and f.params["person"] not in persons:
                raise SpecError(f"person_hidden: unknown person '{f.params['person']}'",
                                location=f.loc, value=f.params["person"], choices=persons)
            if f.kind == "camera_delay" and not self.scenario.vision:
                raise SpecError("camera_delay: the scenario has no camera (vision: true)",
                                location=f.loc)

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
        return np.array([scan(sc, d, self.rng, self.noise.scanner_m) for _ in range(n)])

    def run(self, progress: bool = False, frames: int = 0) -> dict[str, Any]:
        sc, m, d, task, ctrl = self.scene, self.scene.model, self.data, self.task, self.ctrl
        q0 = task.q_nominal.copy()
        reset(sc, d, q0)
        source = (TrackerPersons(self, self._empty_cell_scans())
                  if self.scenario.person_source == "tracker" else GroundTruthPersons(self))
        vision = VisionContour(self) if self.scenario.vision else None
        for _ in range(int(PRELOAD_S / m.opt.timestep)):  # contact established, as the paper
            if self.acceleration:  # the motors hold q_nominal (the brakes, on a real arm)
                d.ctrl[sc.actuators] = (d.qfrc_bias[sc.qvel_adr] + PRELOAD_KP * (
                    q0 - d.qpos[sc.qpos_adr]) - PRELOAD_KD * d.qvel[sc.qvel_adr])
            mujoco.mj_step(m, d)
        d.time = 0.0
        ctrl.reset(d.qpos[sc.qpos_adr].copy())
        n = int(round(self.scenario.duration / CONTROL_DT))
        sub = int(round(CONTROL_DT / m.opt.timestep))
        contact_1khz: list[bool] = []  # in contact after each physics step
        rec: dict[str, list] = {k: [] for k in (
            "t", "q", "qdot", "y", "y_d", "z", "chi_u", "P_diag", "force_true", "contact_xy",
            "contact_s", "y4_true", "persons", "closest", "dist_true", "dists", "y7_weight",
            "arc", "tau")}
        renderer = None
        images = []
        scans, scan_t, scan_persons = [], [], []
        view = mujoco.MjvOption()
        view.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0  # no drawn laser rays in images
        if frames:
            renderer = preview_renderer(m)
        i7 = task.index("y", "y7") if "y7" in task.names["y"] else None
        rel_angles = scan_angles(sc.config) - sc.config.scanner_heading
        force_target = targets(self)[0]
        # where the curvature fed forward comes from (None: no feed-forward)
        ff = self.scenario.curvature_source if self.scenario.curvature_feedforward else None
        skipped = 0
        cycle_s: list[float] = []
        pending: list[tuple[float, int, Any, bool]] = []  # delayed frames: due, k, res, comp
        zhat3: dict[int, float] = {}  # z3's prediction by cycle (the delay's compensation)
        i3 = self.z_index.get("tangent_camera")
        names_q = task.names["q"]
        person_names = [p.name for p in self.scenario.persons]
        encoders = QuantisedEncoders()
        drives = DriveMonitor(ctrl.q_lower, ctrl.q_upper)
        v_max = ctrl.v_max.copy()
        held_before = np.zeros(len(names_q), dtype=bool)
        jitter = np.zeros(n)  # |change of the command| per cycle
        qd_prev: np.ndarray | None = None
        t_wall = time.perf_counter()
        for k in range(n):
            t = k * CONTROL_DT
            persons = self.persons_at(t)
            self._place_persons(persons)
            wp = plate_frame(sc, d)[0][:2]
            dist = np.linalg.norm(persons - wp, axis=1) if len(persons) else np.zeros(0)
            closest = int(np.argmin(dist)) if len(dist) else -1
            if k % SCAN_EVERY == 0:
                hidden = self.faults.hidden(t)
                if hidden:  # the scanner sees nothing of them: out of its sight for the sweep
                    seen = persons.copy()
                    for j, name in enumerate(person_names):
                        if name in hidden:
                            seen[j] = [-40.0 - j, 0.0]
                    self._place_persons(seen)
                mujoco.mj_kinematics(m, d)  # the persons where they are now
                ranges = scan(sc, d, self.rng, self.noise.scanner_m)
                if hidden:
                    self._place_persons(persons)
                ranges = self.faults.occlude(t, ranges, rel_angles, sc.config.scanner_range)
                source.on_scan(t, ranges, wp)
                scans.append(ranges)
                scan_t.append(t)
                scan_persons.append(persons.ravel())
            z3 = None
            z3_fresh = False
            if k % VISION_EVERY == 0:
                if ff == "ground_truth":
                    ctrl.set_curvature(self.truth.kap[self.truth.contact(sc, d)[0]])  # the oracle
                if vision is not None:
                    # a lost frame gives no z3 and no curvature to feed
                    res = None if self.faults.any("camera_lost", t) else vision.frame(t)
                    late = self.faults.camera_delay(t)
                    pending.append((t + (late[0] if late else 0.0), k, res,
                                    bool(late and late[1])))
            while pending and pending[0][0] <= t + 1e-9:  # the frames due now
                _, kc, res, comp = pending.pop(0)
                ok = res is not None and res.ok
                z3_fresh = True
                if ok:
                    z3 = res.theta
                    if comp and kc in zhat3 and k - 1 in zhat3:
                        # the frame's capture time: what the prediction of z3 did since
                        z3 = z3 + float(np.angle(np.exp(1j * (zhat3[k - 1] - zhat3[kc]))))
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
                        tangent_camera=z3, force_drift=self.faults.force_drift(t))
            if "laser" in self.z_index and self.faults.any("laser_dropout", t):
                z[self.z_index["laser"]] = np.nan
            q = d.qpos[sc.qpos_adr].copy()
            quant = self.faults.quantisation(t)
            if quant is not None:  # the encoders' counts (and the loop's reading of them)
                q = encoders.read(q, quant[0], quant[1], qd_prev, CONTROL_DT)
            else:
                encoders.off()
            if not self.acceleration and qd_prev is not None:  # the drives followed?
                held = drives.update(t, d.qpos[sc.qpos_adr], qd_prev, d.qvel[sc.qvel_adr])
                if np.any(held != held_before):
                    ctrl.set_joint_limits(velocity=np.where(held, 1e-9, v_max))
                    held_before = held
            if self.faults.missed(t):
                qd = d.ctrl[sc.actuators].copy()  # missed deadline: the drives keep the last
                skipped += 1
            elif self.acceleration:  # qd: the torques
                self._feed_wrenches()
                qdot = d.qvel[sc.qvel_adr].copy()
                t0 = time.perf_counter()
                qd = ctrl.step_acc(q, qdot, z, t)
                cycle_s.append(time.perf_counter() - t0)
            else:
                t0 = time.perf_counter()
                qd = ctrl.step(q, z, t)
                cycle_s.append(time.perf_counter() - t0)
            d.ctrl[sc.actuators] = qd
            if qd_prev is not None:
                jitter[k] = float(np.linalg.norm(qd - qd_prev))
            qd_prev = np.array(qd, dtype=float)
            for name in self.faults.stuck_joints(t):  # its drive holds where it is
                j = names_q.index(name)
                if self.acceleration:
                    d.ctrl[sc.actuators[j]] = d.qfrc_bias[sc.qvel_adr[j]] - PRELOAD_KD * d.qvel[
                        sc.qvel_adr[j]]
                else:
                    d.ctrl[sc.actuators[j]] = 0.0
            if i3 is not None and self.faults.near("camera_delay", t, 1.1):
                zhat3[k] = float(ctrl.estimate()["z_hat"][i3])
            if z3 is not None:  # was camera 2's tangent taken or gated?
                vision.gated.append(
                    int(ctrl.estimate()["used"][self.z_index["tangent_camera"]] == 2))
            for _ in range(sub):
                mujoco.mj_step(m, d)
                f_now = contact_force(sc, d)
                contact_1khz.append(f_now > 1.0)
            if self.faults.watching(t):
                self._follow_faults(t, z, persons, closest, dist, abs(f_now - force_target),
                                    z3_fresh)
            if k % LOG_EVERY == 0:
                self._record(rec, t, q, qd, z, persons, closest, dist, i7)
            if renderer is not None and k % max(n // frames, 1) == 0:
                renderer.update_scene(d, camera="overview", scene_option=view)
                images.append(renderer.render().copy())
            if progress:
                progress_bar(k, n, t, self.scenario.duration)
        wall = time.perf_counter() - t_wall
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
        ctrl.set_joint_limits(velocity=v_max)
        out["drive_stops"] = [(t, names_q[j]) for t, j in drives.events]
        out["jitter"] = jitter  # |qd_k - qd_k-1| per control cycle
        out["cycle_s"] = np.array(cycle_s)  # the controller's step, from Python
        out["vision"] = None
        if vision is not None:
            vision.close()
            out["vision"] = np.array(vision.log).reshape(-1, 8)
            out["vision_z3_gated"] = np.array(vision.gated, dtype=int)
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

    def _follow_faults(self, t, z, persons, closest, dist, force_err, z3_fresh=False) -> None:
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
            state["z3_fresh"] = z3_fresh and state["vision_ok"]
            state["z3_used"] = used[zi["tangent_camera"]] == 1
        if closest >= 0:
            ix = self.task.index("chi_u", "x_p")
            state["person_err"] = float(np.linalg.norm(est["chi_u"][ix:ix + 2]
                                                       - persons[closest]))
            state["person_dist"] = float(dist[closest])
            if self.distance_bound is not None:
                state["person_dist_ok"] = dist[closest] >= self.distance_bound - 0.05
        self.faults.follow(t, state)

    def _feed_wrenches(self) -> None:
        """The acceleration scheme: the contact wrench that the F/T sensor measures, fed to
        the torques of both arms (the controller's tau = M qdd + h - J_b' w). MuJoCo's force
        sensor gives what the parent (robot 2's flange) exerts on the probe mount: the
        environment's wrench on the flange is its opposite, less the tools' weight. Robot 1's
        plate takes the reaction (Newton's third law through the contact; the cell has one
        F/T sensor) where the force's line of action meets the probe's axis."""
        sc, d, m, ctrl = self.scene, self.data, self.scene.model, self.ctrl
        f, tq = sc.read(d, "ft_force"), sc.read(d, "ft_torque")
        site = m.site("ft").id
        R_s = d.site_xmat[site].reshape(3, 3)
        holder, prober = self.wrench_links
        b2 = m.body(prober).id
        R2 = d.xmat[b2].reshape(3, 3)
        # on the mount from the flange, in the world, without the tools' weight (the
        # tool-weight compensation of every F/T readout; here also the payload's, which the
        # plant compensates)
        mount = m.body("probe_mount").id
        W = m.body_subtreemass[mount] * -m.opt.gravity
        F_w = R_s @ f - W
        T_w = R_s @ tq - np.cross(d.subtree_com[mount] - d.site_xpos[site], W)
        r = d.site_xpos[site] - d.xpos[b2]
        ctrl.set_wrench(prober, np.r_[R2.T @ -F_w, R2.T @ (-T_w + np.cross(r, -F_w))])
        b1 = m.body(holder).id
        R1 = d.xmat[b1].reshape(3, 3)
        p_c = _contact_point(d.site_xpos[site], F_w, T_w, d.site_xpos[m.site("probe_tip").id],
                             d.site_xmat[m.site("probe_tip").id].reshape(3, 3)[:, 2])
        ctrl.set_wrench(holder, np.r_[R1.T @ F_w, R1.T @ np.cross(p_c - d.xpos[b1], F_w)])

    def _record(self, rec, t, q, qd, z, persons, closest, dist, i7) -> None:
        sc, d, ctrl = self.scene, self.data, self.ctrl
        diag = ctrl.diagnostics()
        est = ctrl.estimate()
        i, p_plate, R = self.truth.contact(sc, d)
        y4 = self.truth.y4(sc, d, i, R)  # y4's true value
        rec["t"].append(t)
        rec["q"].append(q)
        # the acceleration scheme commands torques (qd): the joint rates are measured
        rec["qdot"].append(d.qvel[sc.qvel_adr].copy() if self.acceleration else qd)
        rec["tau"].append(qd if self.acceleration else np.full(len(qd), np.nan))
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
