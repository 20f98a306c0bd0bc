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
DEFAULT = ("experiment1", "experiment2", "experiment1_feedforward", "experiment2_feedforward",
           "experiment1_faults")
COLUMNS = (("force_rms_error_N", "force N", 2), ("y3_rms_error_mm", "y3 mm", 3),
           ("y4_rms_deg", "y4 deg", 2), ("tangential_speed_rms_error_mps", "speed mm/s", 2),
           ("contour_rms_error_m", "contour mm", 2), ("contact_lost_s", "lost s", 2),
           ("min_person_distance_m", "min dist m", 3),
           ("person_distance_violation_s", "viol s", 2),
           ("closest_person_rms_error_m", "person m", 3),
           ("vision_tangent_rms_error_deg", "vision deg", 2),
           ("realtime_factor", "x realtime", 2))
SCALE = {"tangential_speed_rms_error_mps": 1e3, "contour_rms_error_m": 1e3}


def _run(name: str, out: str) -> dict[str, Any]:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from itascc.sim.paper import simulate

    summary = simulate(SPEC, name, Path(out) / name, frames=60)
    summary.pop("files", None)
    return summary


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
    args = ap.parse_args(argv)
    import itascc

    gen = Path("generated") / itascc.parse_spec(SPEC).name
    try:  # compiled and built once, before the workers start
        itascc.load(gen, spec=SPEC)
    except itascc.ItasccError:
        itascc.compile(SPEC, gen.parent)
    results: dict[str, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        futures = {n: pool.submit(_run, n, args.out) for n in args.scenarios}
        for n, f in futures.items():
            results[n] = f.result()
            print(f"done: {n}", file=sys.stderr)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "experiments.json").write_text(json.dumps(results, indent=2) + "\n")
    print(table(results))
    print(f"wrote {Path(args.out) / 'experiments.json'} and {args.out}/<scenario>/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
