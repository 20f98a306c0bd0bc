"""The figures of a run of the paper's cell (``summary.json``): force, contact loss, speed
along the contour, y4, the persons' distances and the tracker's and vision's errors."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from itascc.errors import LoopClosureError

if TYPE_CHECKING:
    from itascc.sim.paper.loop import Simulation

SETTLE_S = 2.0  # metrics skip the first seconds (contact being established)


def targets(sim: Simulation) -> tuple[float, float]:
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
    force_target, speed_target = targets(sim)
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
        try:
            y = task.outputs(out["q"][j], u_true)
        except LoopClosureError:  # too far from the last solution (the closest switched):
            task.chi_f = task.manifest["chi_f_nominal"]  # again from the nominal guess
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
        "faults": _fault_windows(sim, out, force_target),
        "cycles_skipped": out.get("cycles_skipped", 0),
        # the drive monitor's detections of a joint not following its command (t, joint)
        "drive_stops": [[round(float(t), 3), j] for t, j in out.get("drive_stops", [])],
        "scheme": sim.task.manifest["control"].get("scheme", "velocity"),
        # the controller's step (EKF, model update, control) from Python, in the loop
        "cycle_us_median": float(np.median(out["cycle_s"]) * 1e6) if len(out.get("cycle_s", []))
        else None,
        **_torque_summary(sim, out),
        "realtime_factor": float(sim.scenario.duration / out["wall_s"]),
        "max_abs_qdot": float(np.max(np.abs(out["qdot"]))),
        "max_qdot_over_limit": float(np.max(np.abs(out["qdot"]) / sim.ctrl.v_max)),
        "all_commands_finite": bool(np.all(np.isfinite(out["qdot"]))),
        **_tracker_summary(sim, out),
        **_vision_summary(out),
    }


def _fault_windows(sim: Simulation, out: dict[str, Any], force_target: float) -> list:
    """Each fault's report with the run's figures over its window, from its start to
    WINDOW_AFTER_S after its end: what each fault costs. ``command_jitter_rad_s`` is the RMS
    of the command's change per control cycle there; ``baseline_jitter_rad_s`` the same over
    the run's cycles outside every fault window (after SETTLE_S)."""
    from itascc.sim.paper.faults import WINDOW_AFTER_S
    from itascc.sim.paper.loop import CONTROL_DT

    faults = [dict(f) for f in out.get("faults", [])]
    if not faults:
        return faults
    t = out["t"]
    jit = out.get("jitter")
    tj = np.arange(len(jit)) * CONTROL_DT if jit is not None else None
    contact = out["contact_1khz"]
    tc = (np.arange(len(contact)) + 1) * out["physics_dt"]
    outside = np.ones(len(tj), bool) if tj is not None else None
    for f in faults:
        lo, hi = f["t"], f["t"] + f["duration_s"] + WINDOW_AFTER_S
        w = (t >= lo) & (t < hi)
        win: dict[str, Any] = {"until_s": round(hi, 4)}
        if w.any():
            win["force_rms_error_N"] = round(float(np.sqrt(np.mean(
                (out["force_true"][w] - force_target) ** 2))), 3)
            win["max_force_error_N"] = round(float(np.max(np.abs(out["force_true"][w]
                                                                 - force_target))), 3)
            win["y4_rms_deg"] = round(float(np.degrees(np.sqrt(np.mean(
                out["y4_true"][w] ** 2)))), 3)
            if np.isfinite(out["dist_true"][w]).any():
                win["min_person_distance_m"] = round(float(np.nanmin(out["dist_true"][w])), 4)
            win["max_qdot_over_limit"] = round(float(np.max(np.abs(out["qdot"][w])
                                                            / sim.ctrl.v_max)), 4)
        wc = (tc >= lo) & (tc < hi)
        win["contact_lost_s"], win["contact_bounces"] = _separations(contact[wc],
                                                                     out["physics_dt"])
        if tj is not None:
            wj = (tj >= lo) & (tj < hi)
            outside &= ~wj
            if wj.any():
                win["command_jitter_rad_s"] = round(float(np.sqrt(np.mean(jit[wj] ** 2))), 5)
        f["window"] = win
    if tj is not None:
        base = outside & (tj >= SETTLE_S)
        if base.any():
            b = round(float(np.sqrt(np.mean(jit[base] ** 2))), 5)
            for f in faults:
                f["window"]["baseline_jitter_rad_s"] = b
    return faults


def _torque_summary(sim: Any, out: dict[str, Any]) -> dict[str, Any]:
    """The acceleration scheme's torques: the peak of each joint, and its fraction of the
    joint's limit (the URDF's effort)."""
    tau = out.get("tau")
    if tau is None or not len(tau) or not np.any(np.isfinite(tau)):
        return {}
    peak = np.max(np.abs(tau), axis=0)
    lim = sim.ctrl.tau_max
    return {"peak_torque_Nm": [round(float(v), 2) for v in peak],
            "peak_torque_fraction": float(np.max(peak / lim))}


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
            "vision_ms_per_frame": float(np.mean(v[:, 7])) if len(v) else None,
            # of the frames whose tangent was given as z3, those the estimator gated
            "vision_z3_gated_fraction": float(np.mean(out["vision_z3_gated"]))
            if len(out.get("vision_z3_gated", ())) else None}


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
