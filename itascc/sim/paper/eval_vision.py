"""Evaluation of camera 2's contour estimator on a logged closed-loop lap, replayed
kinematically: every 0.04 s (25 Hz) the logged joint angles are set, the probe's compliant
mount is deflected so that the probe touches the true contour (the log has no mount state),
camera 2 renders the scene through the camera model, and the estimator's tangent and
curvature are compared with the truth (``true.y4``; ``Contour.sample``'s curvature at
``true.contact_s``). The persons stand where the log has them (``true.<name>.x/y``: what
camera 2 may see behind the plate's edge), and with ``--scenario`` the frames of its
``camera_lost`` faults are dropped as in the closed loop. ``--window T0 T1`` (repeatable) adds
the error and the lost frames over that stretch.

    python -m itascc.sim.paper.eval_vision [--quick] [--log out/experiment1/log.csv]
        [--scenario experiment1_faults] [--window 94 102]

Reference: Smits et al., iTASC, Sec. VI-B.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

import itascc  # noqa: E402
from itascc.sim.paper.scene import Scene, SceneConfig, build_scene, camera_rig  # noqa: E402
from itascc.vision.camera import CameraModel, CameraRenderer  # noqa: E402
from itascc.vision.estimator import VisionConfig, VisionContourEstimator  # noqa: E402
from itascc.vision.geometry import camera_geometry, seed_pixel  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
SPEC = ROOT / "task_specs" / "contour_following.yaml"
DEFAULT_LOG = Path("/work/shared-runs/experiment1/log.csv")


def load_log(path: str | Path, names: list[str]) -> dict[str, np.ndarray]:
    """The named columns of a simulation log."""
    with open(path) as f:
        header = f.readline().strip().split(",")
    idx = [header.index(n) for n in names]
    data = np.loadtxt(path, delimiter=",", skiprows=1, comments="#", usecols=idx, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


class Replay:
    """Sets the cell to a logged configuration: joints, and the probe's mount deflected so
    that the probe (radius R) touches the true contour."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.data = mujoco.MjData(scene.model)
        pts, ang, kap = scene.config.contour.sample(0.0005)
        self.pts, self.ang, self.kap = pts, ang, kap
        m = scene.model
        self.slide = [m.joint(j).qposadr[0] for j in ("probe_x", "probe_y")]
        self.R = float(scene.spec.constants.get("R", 0.01))

    def set(self, q: np.ndarray, deflect: bool = True,
            persons: np.ndarray | None = None) -> mujoco.MjData:
        """The cell at joint angles q, with ``persons`` (k, 2) standing at those positions
        (the scene's first k person bodies; the others where they are)."""
        sc, d, m = self.scene, self.data, self.scene.model
        d.qpos[:] = m.qpos0
        d.qpos[sc.qpos_adr] = q
        if persons is not None:
            for j, xy in enumerate(np.asarray(persons, float).reshape(-1, 2)):
                d.mocap_pos[m.body(f"person{j}").mocapid[0]] = [xy[0], xy[1], 0.0]
        mujoco.mj_forward(m, d)
        if deflect:
            b, s = m.body("plate").id, m.site("probe_tip").id
            Rp, pp = d.xmat[b].reshape(3, 3), d.xpos[b]
            c = Rp.T @ (d.site_xpos[s] - pp)
            i = int(np.argmin(np.sum((self.pts - c[:2]) ** 2, axis=1)))
            off = c[:2] - self.pts[i]
            dist = float(np.linalg.norm(off))
            if dist > 1e-9 and dist < 3 * self.R:
                inside = sc.config.contour.distance(c[:2]) < 0
                nrm = -off / dist if inside else off / dist
                gap = -dist if inside else dist
                move = Rp @ np.r_[nrm * (self.R - gap), 0.0]
                Rs = d.site_xmat[s].reshape(3, 3)
                d.qpos[self.slide] = [move @ Rs[:, 0], move @ Rs[:, 1]]
                mujoco.mj_forward(m, d)
        return d

    def curvature_at(self, s: float) -> float:
        """The true curvature at arc length s (Contour.sample's samples every 0.5 mm)."""
        perim = 0.0005 * len(self.kap)
        return float(self.kap[int(round((s % perim) / 0.0005)) % len(self.kap)])


def person_columns(path: str | Path) -> list[tuple[str, str]]:
    """The (x, y) column names of the logged persons' true positions, in the log's order
    (the scenario's persons, then the faults'), the order of the scene's person bodies."""
    with open(path) as f:
        header = f.readline().strip().split(",")
    return [(c, c[:-2] + ".y") for c in header
            if c.startswith("true.") and c.endswith(".x") and c != "true.contact_x"
            and c[:-2] + ".y" in header]


def camera_lost_windows(scenario: str | None) -> list[tuple[float, float]]:
    """The (start, end) of the scenario's camera_lost faults (none without a scenario)."""
    if not scenario:
        return []
    from itascc.sim.paper.scenario import load_scenario

    sc = load_scenario(SPEC, scenario)
    return [(a, a + f.duration) for f in sc.faults if f.kind == "camera_lost" for a in f.at]


def _window_stats(t_ok, th_err, t_lost, w: tuple[float, float]) -> dict:
    a, b = w
    e = th_err[(t_ok >= a) & (t_ok < b)]
    return {"window_s": [a, b],
            "tangent_rms_error_deg": float(np.degrees(np.sqrt(np.mean(e ** 2))))
            if len(e) else None,
            "tangent_max_error_deg": float(np.degrees(np.max(np.abs(e)))) if len(e) else None,
            "lost_frames": int(np.sum((t_lost >= a) & (t_lost < b)))}


def evaluate(log_path: str | Path = DEFAULT_LOG, quick: bool = False, dt: float = 0.04,
             t_start: float = 2.0, quick_s: float = 20.0, seed: int = 0,
             series: bool = False, scenario: str | None = None,
             windows: tuple[tuple[float, float], ...] = (),
             t_end: float | None = None, config: VisionConfig | None = None) -> dict:
    spec = itascc.parse_spec(SPEC)
    pcols = person_columns(log_path)
    scene = build_scene(spec, SceneConfig(n_persons=max(len(pcols), SceneConfig.n_persons)))
    q_names = [f"{r.name}.{j}" for r in spec.robots for j in r.joints or ()]
    log = load_log(log_path, ["t", *q_names, "true.contact_s", "true.y4",
                              *[c for xy in pcols for c in xy]])
    P = np.column_stack([log[c] for xy in pcols for c in xy]) if pcols else None
    blind = camera_lost_windows(scenario)
    t = log["t"]
    t_last = t[-1] if t_end is None else min(t[-1], t_end)
    t_end = min(t_last, t_start + quick_s) if quick else t_last
    rows = np.searchsorted(t, np.arange(t_start, t_end + 1e-9, dt))
    rows = rows[rows < len(t)]
    Q = np.column_stack([log[n] for n in q_names])
    cam = CameraModel()
    rend = CameraRenderer(scene.model, cam, seed=seed)
    est = VisionContourEstimator(cam, config or VisionConfig())
    rep = Replay(scene)
    rig = camera_rig(scene)
    th_err, k_err, lost, t_render, t_proc, reinit = [], [], 0, [], [], 0
    t_ok, var, t_lost, n_blind = [], [], [], 0
    need_seed = True
    for r in rows:
        if any(a <= t[r] < b for a, b in blind):
            n_blind += 1  # a lost frame: nothing to process (the estimator keeps its state)
            continue
        d = rep.set(Q[r], persons=None if P is None else P[r])
        t0 = time.perf_counter()
        img = rend.capture(d)
        t1 = time.perf_counter()
        T, p, R = camera_geometry(scene.model, d, rig)
        seed_px = seed_pixel(cam, T, p, R) if need_seed else None
        res = est.process(img, T, p, R, seed_px)
        t_proc.append(time.perf_counter() - t1)
        t_render.append(t1 - t0)
        if res.initialised and len(th_err) + lost > 0:
            reinit += 1
        if not res.ok:
            lost += 1
            t_lost.append(t[r])
            need_seed = True  # the user clicks again
            continue
        need_seed = False
        e = (res.theta - log["true.y4"][r] + np.pi) % (2 * np.pi) - np.pi
        th_err.append(e)
        t_ok.append(t[r])
        var.append(res.var)
        k_err.append(res.curvature - rep.curvature_at(log["true.contact_s"][r]))
    rend.close()
    th_err, k_err = np.array(th_err), np.array(k_err)
    n = len(rows) - n_blind
    var = np.array(var)
    extra = {"series": {"t": np.array(t_ok), "theta_error": th_err, "curvature_error": k_err,
                        "var": var}} if series else {}
    return extra | {
        "frames": int(n),
        "duration_s": float(t[rows[-1]] - t[rows[0]]) if n else 0.0,
        "vision_tangent_rms_error_deg": float(np.degrees(np.sqrt(np.mean(th_err ** 2))))
        if len(th_err) else None,
        "vision_tangent_max_error_deg": float(np.degrees(np.max(np.abs(th_err))))
        if len(th_err) else None,
        # the reported standard deviation, to hold against the RMS error
        "vision_tangent_rms_sigma_deg": float(np.degrees(np.sqrt(np.mean(var))))
        if len(var) else None,
        "vision_curvature_rms_error_per_m": float(np.sqrt(np.mean(k_err ** 2)))
        if len(k_err) else None,
        "lost_fraction": lost / n if n else 1.0,
        "reinitialisations": reinit,
        "windows": [_window_stats(np.array(t_ok), th_err, np.array(t_lost), w)
                    for w in windows],
        "camera_lost_frames": n_blind,
        "processing_ms_per_frame": 1e3 * float(np.mean(t_proc)) if n else None,
        "processing_ms_max": 1e3 * float(np.max(t_proc)) if n else None,
        "rendering_ms_per_frame": 1e3 * float(np.mean(t_render)) if n else None,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="about 20 s of the lap")
    ap.add_argument("--log", default=str(DEFAULT_LOG))
    ap.add_argument("--scenario", default=None,
                    help="drop the frames of this scenario's camera_lost faults")
    ap.add_argument("--window", nargs=2, type=float, action="append", default=[],
                    metavar=("T0", "T1"), help="also the error over [T0, T1) s (repeatable)")
    ap.add_argument("--no-prior", action="store_true",
                    help="without the temporal prior (no kinematic prediction, no memory)")
    ap.add_argument("--from", dest="t_start", type=float, default=2.0, help="start (s)")
    ap.add_argument("--to", dest="t_end", type=float, default=None, help="end (s)")
    a = ap.parse_args(argv)
    print(json.dumps(evaluate(a.log, a.quick, t_start=a.t_start, t_end=a.t_end,
                              scenario=a.scenario, windows=tuple(map(tuple, a.window)),
                              config=VisionConfig(predict=False, memory=False)
                              if a.no_prior else None),
                     indent=2))


if __name__ == "__main__":
    main()
