"""The degree-of-freedom budget and rank report of a lowered task (``itascc check``)."""

from __future__ import annotations

from typing import Any

from itascc.lower import LoweredTask
from itascc.structure import blocks


def report(lowered: LoweredTask) -> dict[str, Any]:
    m = lowered.model
    spec = m.spec
    cons = spec.constraints
    levels = sorted({c.level for c in cons})
    return {
        "task": spec.name,
        "dof": m.dims["n_q"],
        "primary": sum(1 for c in cons if c.level == 1),
        "inequality": sum(1 for c in cons if c.kind == "inequality"),
        "velocity_only": sum(1 for c in cons if c.kind == "rate"),
        "secondary": sum(1 for c in cons if c.level == 2),
        "levels": {str(lv): sum(1 for c in cons if c.level == lv) for lv in levels},
        "uncertainty": m.dims["n_u"],
        "measurements": m.dims["n_z"],
        "features": m.dims["n_f"],
        "outputs": m.dims["n_y"],
        "loops": {c.name: {"features": list(c.features), "uncertainty": list(c.uncertainty),
                           "rank": c.rank, "full_rank": c.ok,
                           "singular_values": [float(f"{s:.6g}") for s in c.singular_values],
                           "degenerate": list(c.degenerate),
                           "closure_residual": float(f"{c.residual:.3g}")}
                  for c in lowered.checks},
        "rank_ok": all(c.ok for c in lowered.checks),
        "blocks": [{"joints": [m.q_names[j] for j in b.joints], "rows": len(b.rows)}
                   for b in blocks(lowered.a_pattern, m.dims["n_y"], m.dims["n_q"]).blocks],
        "n_instructions": lowered.n_instructions(),
    }


def format_report(r: dict[str, Any]) -> str:
    lines = [f"task {r['task']}: {r['dof']} joints, {r['features']} feature coordinates, "
             f"{r['uncertainty']} uncertainty coordinates, {r['measurements']} measurements",
             f"  constraints: {r['primary']} primary ({r['inequality']} inequality, "
             f"{r['velocity_only']} velocity-level only), {r['secondary']} secondary; levels "
             + ", ".join(f"{k}: {v}" for k, v in r["levels"].items())]
    free = r["dof"] - r["primary"]
    lines.append(f"  redundancy: {r['dof']} - {r['primary']} primary = {free} "
                 f"degree{'s' if abs(free) != 1 else ''} left to lower levels"
                 if free >= 0
                 else f"  over-constrained: {r['primary']} primary on {r['dof']} joints")
    for name, lp in r["loops"].items():
        status = "ok" if lp["full_rank"] else "SINGULAR, degenerate: " + ", ".join(lp["degenerate"])
        lines.append(f"  loop {name}: J_f rank {lp['rank']}/6 (sigma_min "
                     f"{min(lp['singular_values']):.3g}), features "
                     f"{', '.join(lp['features'])}; uncertainty "
                     f"{', '.join(lp['uncertainty']) or '-'}: {status}")
    lines.append(f"  rank check at the nominal configuration: {'ok' if r['rank_ok'] else 'FAILED'}")
    bl = r["blocks"]
    moved = sum(len(b["joints"]) for b in bl)
    lines.append(f"  structure: {len(bl)} independent block{'s' if len(bl) != 1 else ''} ("
                 + ", ".join(f"{len(b['joints'])} joints x {b['rows']} rows" for b in bl)
                 + (f"); {r['dof'] - moved} joints moved by no row" if moved < r["dof"] else ")"))
    return "\n".join(lines)
