"""The ``itascc`` command: compile, check, --version. Errors print as ``file:line:col: ...``
and exit with status 1; no traceback for an error of the user's input."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Sequence

from itascc._version import __version__
from itascc.errors import ItasccError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="itascc", description="iTASC task compiler: YAML task "
                                "spec -> CasADi -> generated C -> Python extension")
    p.add_argument("--version", action="version", version=f"itascc {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log each stage")
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("compile", help="compile a task spec into DIR/<task>/ and build it")
    c.add_argument("spec")
    c.add_argument("-o", "--out", default="generated", help="output folder (default generated/)")
    c.add_argument("--no-build", action="store_true", help="emit sources only")
    c.add_argument("--march", metavar="CPU",
                   help="build for this processor (gcc -march: native, x86-64-v3, ...); the "
                   "same as ITASCC_MARCH=CPU, which a later load must set too to reuse the "
                   "build (default: the compiler's portable target)")
    k = sub.add_parser("check", help="report the degree-of-freedom budget and the rank check")
    k.add_argument("spec")
    k.add_argument("--json", action="store_true", help="print the report as JSON")
    s = sub.add_parser("simulate", help="run the task on a MuJoCo plant (built from the spec, "
                       "or a scenario's)")
    s.add_argument("spec")
    s.add_argument("--scenario", help="a name in <spec>.scenarios.yaml (default: the plant "
                   "from the spec alone)")
    s.add_argument("--duration", type=float, help="seconds (default: the scenario's, 10)")
    s.add_argument("--solver", choices=("pinv", "qp"), help="default: the scenario's, pinv")
    s.add_argument("--seed", type=int, help="default: the scenario's, 0")
    s.add_argument("--out", help="folder for log.csv, summary.json, plots (default "
                   "out/<task>/<scenario>)")
    s.add_argument("--generated", help="the compiled task (default generated/<task>)")
    s.add_argument("--frames", type=int, default=120, help="frames of run.gif (0: none)")
    s.add_argument("--sample", metavar="DIR/ID", help="run one sample of an itascc sweep "
                   "again, bit for bit, from its params.json (outputs in DIR/ID/replay)")
    from itascc.sweep.cli import add_parser as add_sweep_parser

    add_sweep_parser(sub)
    g = sub.add_parser("graph", help="draw the task as the paper does: frame tree, loops, "
                       "coordinates, outputs, measurements (Graphviz)")
    g.add_argument("spec")
    g.add_argument("-o", "--out", help="task.svg, .png, .pdf or .dot (default <task>.svg)")
    v = sub.add_parser("view", help="one self-contained HTML page: the task in 3D with sliders "
                       "(or replaying a simulation log), the check report, the constraints")
    v.add_argument("spec")
    v.add_argument("-o", "--out", help="the page (default <task>.html)")
    v.add_argument("--log", help="a log.csv of itascc simulate to replay")
    sc = sub.add_parser("schema", help="write the JSON Schema of the spec language (for "
                        "editors)")
    sc.add_argument("-o", "--out", help="file (default: standard output)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(name)s: %(message)s")
    try:
        if args.command == "compile":
            from itascc.check import format_report, report
            from itascc.compiler import compile_task

            if args.march is not None:
                os.environ["ITASCC_MARCH"] = args.march
            res = compile_task(args.spec, args.out, build=not args.no_build)
            print(format_report(report(res.lowered)))
            t = res.seconds
            print(f"wrote {res.path}/ ({', '.join(sorted(res.emitted.files))}); "
                  f"{res.lowered.n_instructions()} CasADi instructions, "
                  f"{res.emitted.manifest['build']['opt']}; compile {sum(t.values()):.1f} s "
                  f"(build {t['build']:.1f} s)")
            return 0
        if args.command == "check":
            from itascc.check import format_report, report
            from itascc.compiler import analyse

            rep = report(analyse(args.spec, strict=False))
            print(json.dumps(rep, indent=2) if args.json else format_report(rep))
            return 0 if rep["rank_ok"] else 1
        if args.command == "simulate" and args.sample:
            from itascc.sweep.cli import replay_main

            return replay_main(args)
        if args.command == "sweep":
            from itascc.sweep.cli import sweep_main

            return sweep_main(args)
        if args.command == "simulate":

            os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
            from itascc import parse_spec
            from itascc.sim.dispatch import simulate

            out = args.out or f"out/{parse_spec(args.spec).name}/{args.scenario or 'default'}"
            summary = simulate(args.spec, args.scenario, out, args.generated,
                               progress=True, frames=args.frames, duration=args.duration,
                               solver=args.solver, seed=args.seed)
            files = summary.pop("files")
            print(json.dumps(summary, indent=2))
            print("wrote " + ", ".join(files))
            return 0
        if args.command == "graph":
            from itascc.graph import write_graph

            print(f"wrote {write_graph(args.spec, args.out)}")
            return 0
        if args.command == "view":
            from itascc.viewer import write_view

            print(f"wrote {write_view(args.spec, args.out, log=args.log)}")
            return 0
        if args.command == "schema":
            from itascc.spec.jsonschema import schema_text

            if args.out:
                from pathlib import Path

                Path(args.out).write_text(schema_text())
                print(f"wrote {args.out}")
            else:
                sys.stdout.write(schema_text())
            return 0
    except ItasccError as e:
        print(f"itascc: error: {e}", file=sys.stderr)
        return 1
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
