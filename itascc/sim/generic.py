"""`itascc simulate` of any task: the compiled controller and estimator in closed loop with
a MuJoCo plant built from the spec (``itascc.sim.plant``), at the control rate of 500 Hz,
the measurements from the plant (``itascc.sim.bindings``), the true outputs and
uncertainty logged beside the controller's (``itascc.sim.results`` writes them)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import itascc
from itascc.model import build_model
from itascc.sim.bindings import Measurements
from itascc.sim.cell import GenericScenario, true_uncertainty
from itascc.sim.plant import build_plant, compile_plant
from itascc.sim.preview import preview_renderer
from itascc.sim.progress import progress_bar
from itascc.sim.truth import TruthModel

CONTROL_DT = 0.002
LOG_EVERY = 5  # 100 Hz


class GenericSimulation:
    def __init__(self, spec_path: Path, scenario: GenericScenario, generated: Path) -> None:
        self.spec_path = Path(spec_path)
        self.spec = spec = itascc.parse_spec(spec_path)
        self.scenario = scenario
        self.task = itascc.load(generated, spec=spec_path)
        self.truth = TruthModel(spec, build_model(spec))
        self.u_true = true_uncertainty(spec, scenario)
        self.rng = np.random.default_rng([scenario.seed, 1])
        self.measurements = Measurements(spec, scenario, self.truth, self.u_true, self.rng)
        plant, mjs = build_plant(spec, scenario, self.truth, self.u_true, CONTROL_DT)
        self.measurements.attach(mjs, plant)
        self.plant = compile_plant(plant, mjs)
        self.data = mujoco.MjData(self.plant.model)
        self.ctrl = self.task.controller(scenario.solver)
        for name, w in scenario.weights.items():
            self.ctrl.set_weight(name, w)

    def weld_forces(self) -> list[float]:
        """The force (N) through each weld of a carried object: the closed chain's internal
        force."""
        m, d = self.plant.model, self.data
        out = []
        for wd in self.plant.welds:
            total = 0.0
            for eq in wd.equalities:
                e = m.equality(eq).id
                rows = np.flatnonzero((d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                                      & (d.efc_id[:d.nefc] == e))
                total = max(total, float(np.linalg.norm(d.efc_force[rows[:3]])))
            out.append(total)
        return out

    def run(self, progress: bool = False, frames: int = 0) -> dict[str, Any]:
        plant, m, d, task, ctrl = self.plant, self.plant.model, self.data, self.task, self.ctrl
        q0 = task.q_nominal.copy()
        plant.reset(d, q0)
        ctrl.reset(q0)
        self.measurements.start(plant)
        sc = self.scenario
        n = int(round(sc.duration / CONTROL_DT))
        sub = int(round(CONTROL_DT / m.opt.timestep))
        p = task.p0.copy()
        rec: dict[str, list] = {k: [] for k in ("t", "q", "qdot", "y", "y_d", "ydot_d",
                                                "y_true", "z", "z_true", "chi_u", "P_diag",
                                                "closure", "weld_N")}
        renderer, images, cam = None, [], None
        if frames:
            renderer = preview_renderer(m)
            cam = _overview_camera(m, d)
        nu = len(self.u_true)
        t_wall = time.perf_counter()
        for k in range(n):
            t = k * CONTROL_DT
            # the sensors and body poses of this q (mj_step leaves those of the step's start)
            mujoco.mj_forward(m, d)
            q = d.qpos[plant.qpos_adr].copy()
            L = self.truth.links(m, d)
            y_true, z_true = self.truth.evaluate(q, L, self.u_true, p)
            z = self.measurements.read(k, t, plant, d, z_true)
            qd = ctrl.step(q, z, t)
            d.ctrl[plant.actuators] = qd
            if k % LOG_EVERY == 0:
                diag, est = ctrl.diagnostics(), ctrl.estimate()
                for key, v in (("t", t), ("q", q), ("qdot", qd), ("y", diag["y"]),
                               ("y_d", diag["y_d"]), ("ydot_d", diag["ydot_d"]),
                               ("y_true", y_true), ("z", z), ("z_true", z_true),
                               ("chi_u", est["chi_u"]), ("P_diag", np.diag(est["P"])[:nu]),
                               ("closure", self.truth.residual), ("weld_N", self.weld_forces())):
                    rec[key].append(np.asarray(v, dtype=float))
            for _ in range(sub):
                mujoco.mj_step(m, d)
            if renderer is not None and k % max(n // frames, 1) == 0:
                renderer.update_scene(d, camera=cam)
                images.append(renderer.render().copy())
            if progress:
                progress_bar(k, n, t, sc.duration)
        wall = time.perf_counter() - t_wall
        self.measurements.close()
        if renderer is not None:
            renderer.close()
        out: dict[str, Any] = {k: np.array(v) for k, v in rec.items()}
        out["wall_s"] = wall
        out["images"] = images
        return out


def _overview_camera(m: mujoco.MjModel, d: mujoco.MjData) -> mujoco.MjvCamera:
    """A free camera looking at the robots from the front-left, far enough for all of them."""
    mujoco.mj_forward(m, d)
    robot = [i for i in range(m.nbody) if "/" in m.body(i).name]
    pts = d.xpos[robot] if robot else np.zeros((1, 3))
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    extent = float(np.max(pts.max(axis=0) - pts.min(axis=0)))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = center
    cam.distance = max(1.5, 2.2 * extent)
    cam.azimuth = 135.0
    cam.elevation = -25.0
    return cam


def simulate_generic(spec_path: Path, scenario: GenericScenario, out_dir: Path,
                     generated: Path, progress: bool = False,
                     frames: int = 120) -> dict[str, Any]:
    from itascc.sim.results import summarize, write_outputs

    sim = GenericSimulation(spec_path, scenario, generated)
    out = sim.run(progress=progress, frames=frames)
    summary = summarize(sim, out)
    write_outputs(sim, out, summary, Path(out_dir))  # summary.json too, with its "files"
    return summary
