"""The QP levels of the controller: their structure (solved by the runtime's dense dual
active-set solver, ``itascc/csrc/qp_dense.c``, on the controller's own memory).

Level l (0-based) is solved over x = qdot with the constraint matrix

    [ equality (and rate) rows of the levels above l   ]  held at the values they reached
    [ inequality rows of level l and above              ]  K (bound - y) + ff
    [ I_n                                               ]  joint velocity and position limits

every row dense; the row counts fix the size of the controller's QP work space.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class QPLevel:
    n_eq: int
    n_ineq: int

    @property
    def n_dense(self) -> int:
        return self.n_eq + self.n_ineq


def levels(rows: list[tuple[str, int]], n_levels: int) -> list[QPLevel]:
    """rows: (kind, level index) of each output row with a constraint."""
    out = []
    for lv in range(n_levels):
        n_eq = sum(1 for k, lev in rows if k in ("equal", "rate") and lev < lv)
        n_ineq = sum(1 for k, lev in rows if k == "inequality" and lev <= lv)
        out.append(QPLevel(n_eq, n_ineq))
    return out
