"""`make bench`: speed, measured in one run, as ratios against a reference in the same run.

- ``jacobians(q, chi_u)`` of the paper task through the generated extension, against the same
  CasADi Functions (Gauss-Newton closure, then A and B) called from Python;
- the compile time of each task spec, stage by stage.

Timings are the best of several repeats of many calls; nothing here is asserted by tests.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import itascc
from itascc.lower import solve_features

ROOT = Path(__file__).resolve().parents[1]
SPECS = ("contour_following", "laser_tracing")


def best_per_call(fn: Callable[[int], None], n: int, repeats: int = 5) -> float:
    """Best mean seconds per call over ``repeats`` runs of ``n`` calls; fn(k) makes call k."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(n):
            fn(k)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m itascc.bench")
    ap.add_argument("-n", type=int, default=20000, help="calls per timing run")
    args = ap.parse_args(argv)
    print(f"itascc {itascc.__version__} benchmark (best of 5 runs, one process, ratios within "
          "this run)\n")
    results = {}
    with tempfile.TemporaryDirectory(prefix="itascc-bench-") as tmp:
        print("compile time per task spec (parse, model, lower, emit, build with gcc):")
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
