"""`make experiments`: the paper's experiments and their variants, each a full lap on the MuJoCo
plant, side by side. Runs the scenarios (two at a time on two cores), writes each one's
outputs to ``OUT/<scenario>/`` and a table of the figures that compare them to
``OUT/experiments.json``, and prints it.

    python -m itascc.sim.experiments [--out out] [--jobs 2] [SCENARIO ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

SPEC = Path("task_specs/contour_following.yaml")
# the acceleration scheme's variant (the _acceleration scenarios run it)
SPEC_ACCELERATION = Path("task_specs/contour_following_acceleration.yaml")
DEFAULT = ("experiment1", "experiment2", "experiment1_feedforward", "experiment2_feedforward",
           "experiment1_faults", "experiment1_acceleration", "experiment2_acceleration")
COLUMNS = (("force_rms_error_N", "force N", 2), ("y3_rms_error_mm", "y3 mm", 3),
           ("y4_rms_deg", "y4 deg", 2), ("tangential_speed_rms_error_mps", "speed mm/s", 2),
           ("contour_rms_error_m", "contour mm", 2), ("contact_lost_s", "lost s", 2),
           ("min_person_distance_m", "min dist m", 3),
           ("person_distance_violation_s", "viol s", 2),
           ("closest_person_rms_error_m", "person m", 3),
           ("vision_tangent_rms_error_deg", "vision deg", 2),
           ("contact_bounces", "bounces", 0), ("peak_torque_fraction", "tau/limit", 2),
           ("cycle_us_median", "cycle us", 1), ("realtime_factor", "x realtime", 2))
SCALE = {"tangential_speed_rms_error_mps": 1e3, "contour_rms_error_m": 1e3}
# tasks other than the paper's, on the plant built from their specs (itascc.sim.generic)
GENERIC = (("task_specs/laser_tracing.yaml", None), ("task_specs/panda_figure.yaml", "trace"),
           ("task_specs/two_arm_carry.yaml", "carry"))


def _run(name: str, out: str) -> dict[str, Any]:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from itascc.sim.paper import simulate

    summary = simulate(SPEC, name, Path(out) / name, frames=60)
    summary.pop("files", None)
    return summary


def _run_generic(spec: str, scenario: str | None, out: str) -> dict[str, Any]:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from itascc.sim.dispatch import simulate

    name = f"{Path(spec).stem}.{scenario or 'default'}"
    summary = simulate(spec, scenario, Path(out) / name, frames=60)
    summary.pop("files", None)
    return summary


def generic_table(results: dict[str, dict[str, Any]]) -> str:
    """Per run: the largest RMS and final error of the first level's true outputs, the
    estimates within 3 sigma of the truth, the joint NEES, the welds' internal force."""
    head = (f"{'task.scenario':<28}{'level-1 rms':>12}{'final':>11}{'settled s':>10}"
            f"{'in 3 sigma':>11}{'NEES/dof':>9}{'weld N':>8}{'x realtime':>11}")
    lines = [head, "-" * len(head)]
    for name, s in results.items():
        first = [o for o in s["outputs"].values() if o["level"] == 1]
        settled = [o["settled_at_s"] for o in first]
        unc = s["uncertainty"]
        nees = s["nees"]
        welds = s.get("welds", {})
        lines.append(
            f"{name:<28}{max(o['rms_error'] for o in first):>12.2e}"
            f"{max(abs(o['final_error']) for o in first):>11.1e}"
            f"{'never' if None in settled else f'{max(settled):.2f}':>10}"
            f"{sum(u['within_3sigma'] for u in unc.values()):>6}/{len(unc):<4}"
            f"{nees['mean'] / nees['dof'] if nees else float('nan'):>9.2f}"
            f"{max((w['max_internal_force_N'] for w in welds.values()), default=0.0):>8.1f}"
            f"{s['realtime_factor']:>11.2f}")
    return "\n".join(lines)


def table(results: dict[str, dict[str, Any]]) -> str:
    head = f"{'scenario':<28}" + "".join(f"{label:>12}" for _, label, _ in COLUMNS)
    lines = [head, "-" * len(head)]
    for name, s in results.items():
        cells = []
        for key, _, digits in COLUMNS:
            v = s.get(key)
            cells.append(f"{'-':>12}" if v is None else
                         f"{v * SCALE.get(key, 1.0):>12.{digits}f}")
        lines.append(f"{name:<28}" + "".join(cells))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m itascc.sim.experiments")
    ap.add_argument("scenarios", nargs="*", default=list(DEFAULT))
    ap.add_argument("--out", default="out")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-generic", action="store_true", help="the paper's experiments only")
    args = ap.parse_args(argv)
    from itascc.compiler import ensure_compiled

    generic = () if args.no_generic else GENERIC
    # every task compiled and built once, before the workers start
    for spec in (SPEC, SPEC_ACCELERATION, *(sp for sp, _ in generic)):
        ensure_compiled(spec)
    results: dict[str, dict[str, Any]] = {}
    others: dict[str, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        futures = {n: pool.submit(_run, n, args.out) for n in args.scenarios}
        gfutures = {f"{Path(sp).stem}.{sc or 'default'}": pool.submit(_run_generic, sp, sc,
                                                                       args.out)
                    for sp, sc in generic}
        for n, f in futures.items():
            results[n] = f.result()
            print(f"done: {n}", file=sys.stderr)
        for n, f in gfutures.items():
            others[n] = f.result()
            print(f"done: {n}", file=sys.stderr)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "experiments.json").write_text(json.dumps(
        {**results, **others}, indent=2) + "\n")
    print(table(results))
    if others:
        print("\nother tasks, on the plant built from their specs:")
        print(generic_table(others))
    print(f"wrote {Path(args.out) / 'experiments.json'} and {args.out}/<scenario>/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
