"""`itascc simulate SPEC [--scenario NAME]`: the scenario's cell, or the generic plant.

Without ``--scenario`` the task runs on the plant built from its spec alone (the default
scenario); a named scenario comes from ``<task>.scenarios.yaml`` and runs on the cell it names
(``cell: contour_plate`` is the paper's, ``itascc.sim.paper``; anything else the generic
plant)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import itascc
from itascc.sim.cell import default_scenario, load_generic, scenario_cell, with_options


def simulate(spec_path: str | Path, scenario: str | None, out_dir: str | Path,
             generated: str | Path | None = None, progress: bool = False, frames: int = 120,
             duration: float | None = None, solver: str | None = None,
             seed: int | None = None) -> dict[str, Any]:
    spec_path = Path(spec_path)
    spec = itascc.parse_spec(spec_path)
    if scenario is not None and scenario_cell(spec_path, scenario) == "contour_plate":
        if (duration, solver, seed) != (None, None, None):
            from itascc.errors import SpecError

            raise SpecError(f"scenario {scenario} runs on the paper's cell: set its duration, "
                            "solver and seed in the scenario file")
        from itascc.sim.paper import simulate as paper_simulate

        return paper_simulate(spec_path, scenario, out_dir, generated, progress=progress,
                              frames=frames)
    sc = default_scenario(spec) if scenario is None else load_generic(spec_path, spec, scenario)
    sc = with_options(sc, duration, solver, seed)
    from itascc.compiler import ensure_compiled
    from itascc.sim.generic import simulate_generic

    gen = ensure_compiled(spec_path, generated)
    return simulate_generic(spec_path, sc, Path(out_dir), gen, progress=progress, frames=frames)
