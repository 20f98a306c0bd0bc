"""``itascc sweep SPEC --sweep NAME --out DIR`` and ``itascc simulate SPEC --sample DIR/ID``
(imported by ``itascc.cli`` to build its parser: nothing heavy at module level)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def add_parser(sub) -> argparse.ArgumentParser:
    w = sub.add_parser("sweep", help="Monte Carlo validation: a sweep of <spec>.sweeps.yaml "
                       "over randomized plants, results table and report")
    w.add_argument("spec")
    w.add_argument("--sweep", required=True, help="a name in <spec>.sweeps.yaml")
    w.add_argument("--out", help="folder of the sweep (default out/<task>/sweeps/<name>); "
                   "a rerun into it runs only the unfinished samples")
    w.add_argument("--file", help="the sweep file (default <spec>.sweeps.yaml)")
    w.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine (default); ray: Ray tasks")
    w.add_argument("--workers", type=int, help="local processes, or the CPUs of the local "
                   "Ray (default: all cores)")
    w.add_argument("--address", help="with --engine ray: a running Ray cluster (e.g. "
                   "ray://host:10001 or auto); default: a local Ray started for the sweep")
    w.add_argument("--limit", type=int, help="run only the first N samples (a rerun without "
                   "it goes on with the rest)")
    w.add_argument("--retry-failed", action="store_true", help="run the failed samples again")
    w.add_argument("--report-only", action="store_true", help="write the report of DIR's "
                   "results without running anything")
    w.add_argument("--generated", help="the compiled task (default generated/<task>)")
    return w


def sweep_main(args) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import itascc
    from itascc.sweep.engines import run_sweep
    from itascc.sweep.report import write_report
    from itascc.sweep.spec import load_sweep

    spec_path = Path(args.spec)
    spec = itascc.parse_spec(spec_path)
    sweep = load_sweep(spec_path, args.sweep, Path(args.file) if args.file else None)
    out = Path(args.out or f"out/{spec.name}/sweeps/{sweep.name}")
    gen = Path(args.generated) if args.generated else Path("generated") / spec.name
    if not args.report_only:
        from itascc.compiler import ensure_compiled

        ensure_compiled(spec_path, gen)  # once here, not by each worker
        counts = run_sweep(spec_path, sweep, out, gen, engine=args.engine,
                           workers=args.workers, address=args.address, limit=args.limit,
                           retry_failed=args.retry_failed, progress=True)
        print(json.dumps(counts, indent=2))
    files = write_report(out, sweep, spec_path)
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


def replay_main(args) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from itascc.sweep.sample import replay

    summary, diffs = replay(Path(args.sample), Path(args.spec),
                            Path(args.out) if args.out else None, frames=args.frames,
                            progress=True,
                            generated=Path(args.generated) if args.generated else None)
    files = summary.pop("files", [])
    print(json.dumps(summary, indent=2))
    print("wrote " + ", ".join(files))
    if diffs:
        print("the replay differs from the sweep's row:\n  " + "\n  ".join(diffs),
              file=sys.stderr)
        return 1
    print(f"sample {args.sample}: the same figures as the sweep's row, bit for bit")
    return 0
