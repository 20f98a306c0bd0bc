"""`make bench`: speed, measured in one run, as ratios against a reference in the same run.

- ``jacobians(q, chi_u)`` of the paper task through the generated extension, against the same
  CasADi Functions (Gauss-Newton closure, then A and B) called from Python;
- the compile time of each task spec, stage by stage;
- the scaling table: N UR5 arms with a 6-D pose loop each and a posture level
  (itascc/bench_tasks.py), 6 to 48 DOF: compile time, CasADi instructions, the closed-loop step
  of both solvers from Python, side by side with placo and mink on the same URDF and targets
  (itascc/bench_peers.py, run by the peers' own venv in its own process when it exists:
  ``make bench`` makes it);
- the repository's other task specs (two arms coupled through a held object, a 7-DOF arm,
  the laser task): the same closed-loop step of both solvers;
- the acceleration level: one UR5 with a 6-D pose task and the posture, the cycle of TSID
  (itascc/bench_tsid.py, in its own venv ``.venv-tsid``) on the same URDF and targets.

Timings are the best of several repeats of many calls; nothing here is asserted by tests.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import itascc
from itascc.bench_tasks import write_n_arm
from itascc.lower import solve_features

ROOT = Path(__file__).resolve().parents[1]
SPECS = ("contour_following", "laser_tracing")
ARMS = (1, 2, 4, 8)  # 6, 12, 24, 48 DOF
PEERS_PYTHON = Path(os.environ.get("ITASCC_BENCH_PEERS", ROOT / ".venv-bench" / "bin" / "python"))
TSID_PYTHON = Path(os.environ.get("ITASCC_BENCH_TSID", ROOT / ".venv-tsid" / "bin" / "python"))


def best_per_call(fn: Callable[[int], None], n: int, repeats: int = 5) -> float:
    """Best mean seconds per call over ``repeats`` runs of ``n`` calls; fn(k) makes call k."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(n):
            fn(k)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def steps_timer(ctrl: Any, qs: np.ndarray, zs: np.ndarray, ts: np.ndarray
                ) -> Callable[[], float]:
    """A function that times one run of ``ctrl.step(q, z, t, out)`` along the rows of qs and
    zs at the times ts (mean seconds per call), the controller going on from run to run. The
    rows are made before the clock starts, and out is preallocated: the loop times the call,
    not numpy's indexing of the arrays (a view made and freed a call: 0.2 to 0.4 us of the
    6-DOF step's 1.8 us before the ninth speed session)."""
    step, out = ctrl.step, np.empty(qs.shape[1])
    rows = list(zip(list(qs), list(zs), ts.tolist()))

    def run() -> float:
        t0 = time.perf_counter()
        for q, z, t in rows:
            step(q, z, t, out)
        return (time.perf_counter() - t0) / len(rows)

    return run


def best_steps(ctrl: Any, qs: np.ndarray, zs: np.ndarray, ts: np.ndarray,
               repeats: int = 5) -> float:
    """Best of ``repeats`` runs of steps_timer's loop."""
    run = steps_timer(ctrl, qs, zs, ts)
    return min(run() for _ in range(repeats))


def trajectory(q0: np.ndarray, n: int) -> np.ndarray:
    """A smooth joint trajectory at a 500 Hz cycle (about 0.2 rad/s per joint)."""
    t = np.arange(n)[:, None] * 0.002
    phase = np.arange(q0.size)[None, :]
    return q0[None, :] + 0.05 * np.sin(4.0 * t + phase)


def bench_jacobians(res: itascc.CompileResult, n: int) -> list[tuple[str, float]]:
    task = itascc.load(res.path)
    fns = res.lowered.functions
    gn, yAB = fns["gn"], fns["yAB"]
    u, p = task.chi_u0, task.p0
    qs = trajectory(task.q_nominal, n)
    state = {"x": res.lowered.chi_f_nominal.copy()}

    def casadi_moving(k: int) -> None:
        x, _, _ = solve_features(gn, qs[k], state["x"], u, p)
        state["x"] = x
        yAB(qs[k], x, u, p)

    def casadi_fixed(k: int) -> None:
        x, _, _ = solve_features(gn, qs[0], state["x"], u, p)
        yAB(qs[0], x, u, p)

    task.reset()
    ext_moving = best_per_call(lambda k: task.jacobians(qs[k], u), n)
    ext_fixed = best_per_call(lambda k: task.jacobians(qs[0], u), n)
    ca_moving = best_per_call(casadi_moving, max(n // 10, 50))
    state["x"] = res.lowered.chi_f_nominal.copy()
    ca_fixed = best_per_call(casadi_fixed, max(n // 10, 50))
    return [("moving q (Gauss-Newton re-closes the loops each call)", ext_moving, ca_moving),
            ("fixed q (loops already closed)", ext_fixed, ca_fixed)]


class PythonReference:
    """The pinv control law of templates/control.c.j2, written with the task's CasADi
    Functions and numpy: the reference the generated step is measured against."""

    def __init__(self, res: itascc.CompileResult, task: itascc.Task) -> None:
        f = res.lowered.functions
        self.gn, self.yAB = f["gn"], f["yAB"]
        self.x = res.lowered.chi_f_nominal.copy()
        self.u, self.p, self.udot = task.chi_u0, task.p0, np.zeros(task.dims["n_u"])
        cons = task.manifest["constraints"]
        ctl = task.manifest["control"]
        self.rows = sorted(cons, key=lambda c: c["row"])
        self.lam, self.eps = ctl["damping"], ctl["sigma_threshold"]
        self.wq = np.ones(task.dims["n_q"])
        self.active = {c["row"]: 0 for c in cons if c["kind"] == "inequality"}
        self.levels = sorted({c["level_index"] for c in cons})

    def step(self, q: np.ndarray, t: float) -> np.ndarray:
        self.x, _, _ = solve_features(self.gn, q, self.x, self.u, self.p)
        y, A, B = (np.asarray(m) for m in self.yAB(q, self.x, self.u, self.p)[:3])
        y = y.ravel()
        ff = B @ self.udot
        b, w, lev = np.zeros(len(y)), np.zeros(len(y)), np.zeros(len(y), dtype=int)
        for c in self.rows:
            i = c["row"]
            lev[i], w[i] = c["level_index"], c["weight"]
            if c["kind"] == "equal":
                b[i] = c["gain"] * (c["profile"]["params"][0] - y[i]) + ff[i]
            elif c["kind"] == "rate":
                b[i] = c["profile"]["params"][0] + ff[i]
            else:
                lo = c["lower"] if c["lower"] is not None else -np.inf
                if y[i] < lo:
                    self.active[i] = -1
                elif self.active[i] == -1 and y[i] > lo + c["band"]:
                    self.active[i] = 0
                if self.active[i]:
                    b[i] = c["gain"] * (lo - y[i]) + ff[i]
                else:
                    w[i] = 0.0
        n = A.shape[1]
        Z, xs = np.eye(n), np.zeros(n)
        sq = 1.0 / np.sqrt(self.wq)
        for lv in self.levels:
            rows = np.flatnonzero((lev == lv) & (w > 0))
            if rows.size == 0 or Z.shape[1] == 0:
                continue
            sw = np.sqrt(w[rows])
            As = sw[:, None] * A[rows] * sq[None, :]
            G = As @ Z
            bt = sw * b[rows] - As @ xs
            U, s, Vt = np.linalg.svd(G, full_matrices=True)
            tol = 1e-10 * max(s.max(initial=0.0), 1.0)
            keep = s > tol
            smin = s[keep].min(initial=np.inf)
            lam2 = self.lam ** 2 * (1 - (smin / self.eps) ** 2) if smin < self.eps else 0.0
            k = int(keep.sum())
            xs = xs + Z @ (Vt[:k].T @ ((s[:k] / (s[:k] ** 2 + lam2)) * (U[:, :k].T @ bt)))
            Z = Z @ Vt[k:].T
        return sq * xs


def bench_step(res: itascc.CompileResult, n: int) -> list[tuple[str, float, float | None]]:
    task = itascc.load(res.path)
    qs = trajectory(task.q_nominal, n)
    none = np.full(task.dims["n_z"], np.nan)
    # measurements as the sensors would give them at each cycle's q, with noise (laser
    # distance and camera tangent absent); before the ninth speed session's bench, 200 of them
    # were taken in turn along the trajectory, each from a q up to 2 s of it away
    rng = np.random.default_rng(0)
    zs = np.array([task.measurements(q, task.chi_u0) for q in qs])
    zs = zs + 0.001 * rng.standard_normal(zs.shape)
    zs[:, [2, 5]] = np.nan
    out = []
    ts = 0.002 * np.arange(n)
    for solver in ("pinv", "qp"):
        ctrl = task.controller(solver)
        ctrl.set_estimation(False)
        t_moving = best_steps(ctrl, qs, np.broadcast_to(none, zs.shape), ts)
        t_fixed = best_steps(ctrl, np.broadcast_to(qs[0], qs.shape),
                             np.broadcast_to(none, zs.shape), np.zeros(n))
        out.append((f"{solver}, control only, moving q", t_moving, None))
        out.append((f"{solver}, control only, fixed q", t_fixed, None))
        ctrl = task.controller(solver)
        t_cycle = best_steps(ctrl, qs, zs, ts)
        out.append((f"{solver}, whole cycle: EKF (4 of 6 z) + model update + control",
                    t_cycle, None))
    ref = PythonReference(res, task)
    m = max(n // 20, 50)
    t_ref = best_per_call(lambda k: ref.step(qs[k], 0.002 * k), m)
    ctrl = task.controller("pinv")
    ctrl.set_estimation(False)
    ctrl.reset(qs[0])
    check = [np.max(np.abs(ctrl.step(qs[k], none, 0.002 * k) - ref.step(qs[k], 0.002 * k)))
             for k in range(50)]
    out[0] = (out[0][0], out[0][1], t_ref)
    out.append((f"(generated pinv vs reference: max |qdot difference| {max(check):.1e} rad/s)",
                float("nan"), None))
    return out


def closed_loop_timer(task: itascc.Task, solver: str, n: int,
                      estimation: bool = True) -> Callable[[], float]:
    """A closed kinematic loop of ``ctrl.step`` from Python (q integrates the command at 500
    Hz, as the peers' own loops do), run once and recorded; returns a function that times one
    run of its steps on the recorded q (the same work per step, without the numpy arithmetic
    of the integration in the timing): mean seconds per step."""
    ctrl = task.controller(solver)
    ctrl.set_estimation(estimation)
    z = np.full(task.dims["n_z"], np.nan)
    qs = np.empty((n + 100, task.dims["n_q"]))
    q = task.q_nominal.copy()
    for k in range(n + 100):
        qs[k] = q
        q = q + 0.002 * ctrl.step(q, z, 0.002 * k)
    out = np.empty(task.dims["n_q"])
    step = ctrl.step
    rows = [(qk, 0.002 * k) for k, qk in enumerate(list(qs))]  # made before the clock starts

    def run() -> float:
        ctrl.reset(qs[0])
        for q, t in rows[:100]:
            step(q, z, t, out)
        timed = rows[100:]
        t0 = time.perf_counter()
        for q, t in timed:
            step(q, z, t, out)
        return (time.perf_counter() - t0) / n

    return run


def best_interleaved(runs: list[Callable[[], float]], repeats: int = 5) -> list[float]:
    """Each timer's best of ``repeats``, the timers taken in turn: a transient slowdown of
    the shared machine (a few hundred ms, now and then) falls on one repeat of several cells,
    not on every repeat of one."""
    best = [np.inf] * len(runs)
    for _ in range(repeats):
        for i, run in enumerate(runs):
            best[i] = min(best[i], run())
    return best


def closed_loop_step(task: itascc.Task, solver: str, n: int, estimation: bool = True) -> float:
    """Best of 5 runs of closed_loop_timer's loop."""
    return best_interleaved([closed_loop_timer(task, solver, n, estimation)])[0]


def _run_in_venv(python: Path, script: str, job: Path, n: int) -> dict:
    if not python.exists():
        return {"error": f"no peer venv at {python} (make bench creates it)"}
    proc = subprocess.run([str(python), str(ROOT / "itascc" / script), str(job),
                           "-n", str(n)], capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
    return json.loads(proc.stdout)


def closed_loop_step_acc(task: itascc.Task, solver: str, n: int) -> float:
    """Best mean seconds of ``ctrl.step_acc`` from Python along a recorded closed loop of the
    acceleration scheme (q, qdot integrate the solved qdd at 500 Hz), as closed_loop_step."""
    ctrl = task.controller(solver)
    nq = task.dims["n_q"]
    z = np.full(task.dims["n_z"], np.nan)
    qs, qds = np.empty((n + 100, nq)), np.empty((n + 100, nq))
    q, qd, dt = task.q_nominal.copy(), np.zeros(nq), 0.002
    for k in range(n + 100):
        qs[k], qds[k] = q, qd
        ctrl.step_acc(q, qd, z, dt * k)
        qdd = ctrl.diagnostics()["qdd"]
        q, qd = q + dt * qd + 0.5 * dt * dt * qdd, qd + dt * qdd
    out = np.empty(nq)
    step = ctrl.step_acc
    rows = [(qk, qdk, dt * k) for k, (qk, qdk) in enumerate(zip(list(qs), list(qds)))]
    best = np.inf
    for _ in range(5):
        ctrl.reset(qs[0])
        for q, qd, t in rows[:100]:
            step(q, qd, z, t, out)
        timed = rows[100:]
        t0 = time.perf_counter()
        for q, qd, t in timed:
            step(q, qd, z, t, out)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def run_peers(job: Path, n: int) -> dict:
    return _run_in_venv(PEERS_PYTHON, "bench_peers.py", job, n)


def run_tsid(job: Path, n: int) -> dict:
    """TSID on the N-arm cell ``job`` (bench_tasks' JSON), ``n`` cycles at 500 Hz: its
    ``cycle_s`` (computeProblemData + solve + getAccelerations, best of 5) and the tool's
    ``final_position_error_m`` / ``final_rotation_error_rad``, or ``error``."""
    r = _run_in_venv(TSID_PYTHON, "bench_tsid.py", job, n)
    return r.get("tsid", r)


def bench_scaling(tmp: Path, n: int, peers: bool) -> None:
    print("\nscaling: N UR5 arms, a 6-D pose loop each (level 1) and the posture (level 2), "
          "velocity limits;\nclosed-loop cycle from Python, best of 5 (taken in turn across "
          "the table); peers on the same URDF,\ntargets and posture weight:")
    head = (f"  {'DOF':>4} {'compile':>8} {'instr':>7} {'blocks':>6} {'pinv':>9} {'per 6':>7} "
            f"{'qp':>9} {'qp/pinv':>7} {'placo':>9} {'mink':>9}")
    print(head)
    cases = []
    for arms in ARMS:
        spec = write_n_arm(arms, tmp / f"n_arm_{arms}")
        t0 = time.perf_counter()
        res = itascc.compile(spec, tmp / "out")
        tc = time.perf_counter() - t0
        task = itascc.load(res.path)
        timers = [closed_loop_timer(task, "pinv", n), closed_loop_timer(task, "qp", n)]
        cases.append((arms, spec, res, task, tc, timers))
    times = best_interleaved([t for case in cases for t in case[5]])
    rows = []
    for i, (arms, spec, res, task, tc, _) in enumerate(cases):
        tp, tq = times[2 * i], times[2 * i + 1]
        peer = run_peers(spec.with_suffix(".json"), max(n // 10, 200)) if peers else {}
        cells = []
        for name in ("placo", "mink"):
            r = peer.get(name, {})
            cells.append(f"{r['cycle_s'] * 1e6:7.1f} us" if "cycle_s" in r else f"{'-':>9}")
        nb = len(task.manifest["structure"]["blocks"])
        print(f"  {6 * arms:>4} {tc:6.2f} s {res.lowered.n_instructions():>7} {nb:>6} "
              f"{tp * 1e6:6.2f} us {tp * 1e6 / arms:5.2f}us {tq * 1e6:6.2f} us {tq / tp:6.2f}x "
              f"{cells[0]} {cells[1]}", flush=True)
        rows.append((arms, peer))
    for arms, peer in rows:
        for name, r in peer.items():
            if "error" in r:
                print(f"  ({6 * arms} DOF, {name}: {r['error']})")
            elif arms == ARMS[-1]:
                print(f"  ({6 * arms} DOF, {name}: largest tool position error left "
                      f"{r['final_position_error_m'] * 1e3:.2f} mm after its timed cycles)")


def bench_native(tmp: Path, n: int) -> None:
    """The paper task and the N-arm task at 6 and 48 DOF built for this processor
    (ITASCC_MARCH=native) against the default, portable build, timed in turn."""
    from itascc.build import MARCH_ENV

    print(f"\nbuilt for this processor ({MARCH_ENV}=native: not portable to another "
          "machine) against the\ndefault build, timed in turn, best of 5:")
    prev = os.environ.get(MARCH_ENV)
    builds = {}
    try:
        for march in ("", "native"):
            os.environ[MARCH_ENV] = march
            paper = itascc.load(itascc.compile(ROOT / "task_specs" / "contour_following.yaml",
                                               tmp / f"native{march}").path)
            arms = [itascc.load(itascc.compile(write_n_arm(a, tmp / f"n_arm_{a}"),
                                               tmp / f"native{march}").path) for a in (1, 8)]
            builds[march] = (paper, arms)
    finally:
        if prev is None:
            os.environ.pop(MARCH_ENV, None)
        else:
            os.environ[MARCH_ENV] = prev
    paper = builds[""][0]
    qs = trajectory(paper.q_nominal, n)
    rng = np.random.default_rng(0)
    zs = np.array([paper.measurements(q, paper.chi_u0) for q in qs])
    zs = zs + 0.001 * rng.standard_normal(zs.shape)
    zs[:, [2, 5]] = np.nan
    none = np.full(zs.shape, np.nan)
    ts = 0.002 * np.arange(n)
    cases = ("paper task, pinv, control only, moving q", "paper task, pinv, whole cycle",
             "N-arm 6 DOF, pinv", "N-arm 48 DOF, pinv")
    timers = []
    for march in ("", "native"):
        paper, arms = builds[march]
        ctrl = paper.controller("pinv")
        ctrl.set_estimation(False)
        timers += [steps_timer(ctrl, qs, none, ts),
                   steps_timer(paper.controller("pinv"), qs, zs, ts),
                   closed_loop_timer(arms[0], "pinv", n), closed_loop_timer(arms[1], "pinv", n)]
    times = best_interleaved(timers)
    k = len(cases)
    print(f"  {'case':<42} {'default':>10} {'native':>10} {'ratio':>7}")
    for i, label in enumerate(cases):
        print(f"  {label:<42} {times[i] * 1e6:7.2f} us {times[k + i] * 1e6:7.2f} us "
              f"{times[i] / times[k + i]:6.3f}x")


OTHER_SPECS = ("two_arm_carry", "four_arm_carry", "panda_figure", "laser_tracing")


def bench_specs(tmp: Path, n: int, compiled: dict[str, itascc.CompileResult]) -> None:
    """The repository's other task specs, the same closed-loop step as the scaling table:
    two arms coupled through the object they hold (a first level that is not square, three
    levels: the pivoted QR path), a 7-DOF arm on an uncertain surface, the laser task."""
    print("\nother task specs: closed-loop step from Python, control only (estimation off), "
          "best of 5:")
    print(f"  {'spec':<16} {'DOF':>4} {'levels':>6} {'blocks':>6} {'compile':>8} {'pinv':>9} "
          f"{'per 6':>7} {'qp':>9} {'qp/pinv':>7}")
    cases = []
    for name in OTHER_SPECS:
        t0 = time.perf_counter()
        res = compiled.get(name) or itascc.compile(ROOT / "task_specs" / f"{name}.yaml", tmp)
        total = time.perf_counter() - t0 if name not in compiled else sum(res.seconds.values())
        task = itascc.load(res.path)
        timers = [closed_loop_timer(task, s, n, estimation=False) for s in ("pinv", "qp")]
        cases.append((name, task, total, timers))
    times = best_interleaved([t for case in cases for t in case[3]])
    for i, (name, task, total, _) in enumerate(cases):
        mf = task.manifest
        nq = task.dims["n_q"]
        t_pinv, t_qp = times[2 * i], times[2 * i + 1]
        print(f"  {name:<16} {nq:>4} {mf['levels']:>6} {len(mf['structure']['blocks']):>6} "
              f"{total:6.2f} s {t_pinv * 1e6:6.2f} us {t_pinv * 1e6 * 6 / nq:5.2f}us "
              f"{t_qp * 1e6:6.2f} us {t_qp / t_pinv:6.2f}x")


def bench_acceleration(tmp: Path, n: int, peers: bool) -> None:
    print("\nacceleration level: one UR5, 6-D pose of tool0 (kp 100, kd 20) and the posture "
          "(weight 0.01),\njoint velocity bounds, 500 Hz, the N-arm targets; per cycle from "
          "Python, best of 5:")
    spec = write_n_arm(1, tmp / "acceleration")
    # itascc on the same task in the acceleration scheme: every row at bandwidth 10 rad/s,
    # critically damped (kp 100, kd 20), the task's spec extended
    acc = spec.with_name("n_arm_1_acceleration.yaml")
    acc.write_text(f"task: n_arm_1_acceleration\nextends: {spec.name}\n"
                   "control: {scheme: acceleration, bandwidth: 10.0}\n")
    t_vel = closed_loop_step(itascc.load(itascc.compile(spec, tmp / "out").path), "pinv", n)
    task = itascc.load(itascc.compile(acc, tmp / "out").path)
    for solver in ("pinv", "qp"):
        t_acc = closed_loop_step_acc(task, solver, n)
        print(f"  {'itascc ' + solver:<24} {t_acc * 1e6:7.2f} us  ({t_acc / t_vel:.2f} times "
              "the velocity scheme's pinv step)")
    r = run_tsid(spec.with_suffix(".json"), n) if peers else {"error": "skipped"}
    if "cycle_s" in r:
        print(f"  {'tsid (eiquadprog)':<24} {r['cycle_s'] * 1e6:7.2f} us  (tool error left "
              f"{r['final_position_error_m'] * 1e3:.2f} mm, "
              f"{r['final_rotation_error_rad'] * 1e3:.2f} mrad)")
    else:
        print(f"  {'tsid (eiquadprog)':<24} {'-':>7}     ({r['error']})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m itascc.bench")
    ap.add_argument("-n", type=int, default=20000, help="calls per timing run")
    ap.add_argument("--no-peers", action="store_true", help="skip placo, mink and tsid")
    ap.add_argument("--only-scaling", action="store_true", help="the scaling table alone")
    args = ap.parse_args(argv)
    print(f"itascc {itascc.__version__} benchmark (best of 5 runs, one process, ratios within "
          "this run)\n")
    results = {}
    from itascc.build import cache_dir, warm_cache

    t_warm = warm_cache()  # before any compile is timed: once per machine, not per task
    warm = ("no object cache (not writable): built with every task" if cache_dir() is None
            else f"built now in {t_warm:.2f} s" if t_warm > 0.05 else "cached")
    with tempfile.TemporaryDirectory(prefix="itascc-bench-") as tmp:
        if args.only_scaling:
            bench_scaling(Path(tmp), args.n // 4, not args.no_peers)
            bench_acceleration(Path(tmp), args.n // 4, not args.no_peers)
            return 0
        print("compile time per task spec (parse, model, lower, emit, build with gcc; the "
              f"task-independent runtime\nobjects, built once per machine: {warm}):")
        for name in SPECS:
            t0 = time.perf_counter()
            r = itascc.compile(ROOT / "task_specs" / f"{name}.yaml", Path(tmp))
            total = time.perf_counter() - t0
            results[name] = r
            st = ", ".join(f"{k} {v:.2f}" for k, v in r.seconds.items())
            print(f"  {name:<18} {total:6.2f} s  ({st}; {r.lowered.n_instructions()} "
                  f"instructions, {r.emitted.manifest['build']['opt']})")
        print("\njacobians(q, chi_u) -> (A, B) of contour_following "
              "(n_q 12, n_f 24, n_u 7, n_y 22), per call:")
        rows = bench_jacobians(results["contour_following"], args.n)
        print(f"  {'case':<56} {'extension':>10} {'CasADi+Py':>10} {'ratio':>7}")
        for label, ext, ca_t in rows:
            print(f"  {label:<56} {ext * 1e6:8.2f} us {ca_t * 1e6:8.1f} us {ca_t / ext:6.1f}x")
        print("\ncontroller.step(q, z, t) -> qdot of contour_following (10 + 12 rows, 2 levels), "
              "per cycle:")
        print(f"  {'case':<56} {'generated':>10} {'CasADi+numpy':>12} {'ratio':>7}")
        for label, ext, ref in bench_step(results["contour_following"], args.n // 2):
            if not np.isfinite(ext):
                print(f"  {label}")
            elif ref is None:
                print(f"  {label:<56} {ext * 1e6:8.2f} us")
            else:
                print(f"  {label:<56} {ext * 1e6:8.2f} us {ref * 1e6:10.1f} us "
                      f"{ref / ext:6.1f}x")
        bench_scaling(Path(tmp), args.n // 4, not args.no_peers)
        bench_specs(Path(tmp), args.n // 4, results)
        bench_acceleration(Path(tmp), args.n // 4, not args.no_peers)
        bench_native(Path(tmp), args.n // 4)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
