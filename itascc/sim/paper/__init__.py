"""The MuJoCo plant of the paper's experiment (Smits et al., iTASC, Sec. VII): the
contour-following cell built from the task's own robot files (``scene``), the scenario file
(``scenario``), sensors and faults, the people tracker's and camera 2's adapters
(``sources``), the closed loop (``loop``), the ground truth (``truth``), the figures of a run
(``metrics``) and its files (``files``). ``simulate`` runs one scenario of the scenario file's
``cell: contour_plate``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from itascc.compiler import ensure_compiled
from itascc.sim.paper.files import write_outputs
from itascc.sim.paper.loop import Simulation
from itascc.sim.paper.metrics import summarize
from itascc.sim.paper.scenario import load_scenario

__all__ = ["Simulation", "simulate", "summarize", "write_outputs"]


def simulate(spec_path: str | Path, scenario: str, out_dir: str | Path,
             generated: str | Path | None = None, progress: bool = False,
             frames: int = 120) -> dict[str, Any]:
    sc = load_scenario(Path(spec_path), scenario)
    spec_path = sc.task_spec or Path(spec_path)  # the scenario's variant of the task, if any
    sim = Simulation(spec_path, sc, ensure_compiled(spec_path, generated))
    out = sim.run(progress=progress, frames=frames)
    summary = summarize(sim, out)
    summary["files"] = [str(p) for p in write_outputs(sim, out, summary, Path(out_dir))]
    (Path(out_dir) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
