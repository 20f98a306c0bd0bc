"""What the compiler knows of the task's structure before it runs: the independent blocks of
the control problem.

Two joints are coupled when some output row of A depends on both (structurally: CasADi's
sparsity of A, a superset of its nonzeros at every configuration). The connected components
of that relation, with their rows, are independent problems at every priority level: the
rows of one block never act on the joints of another, so the prioritised least squares and
the QP hierarchy separate exactly, whatever levels, weights and kinds the rows are given at
run time. N arms with a loop each are N blocks; two arms holding one object are one.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Block:
    joints: tuple[int, ...]
    rows: tuple[int, ...]


@dataclass(frozen=True)
class Structure:
    blocks: tuple[Block, ...]
    free_rows: tuple[int, ...]  # rows that act on no joint (their residual is their |b|)

    @property
    def max_joints(self) -> int:
        return max((len(b.joints) for b in self.blocks), default=1)

    @property
    def max_rows(self) -> int:
        return max((len(b.rows) for b in self.blocks), default=1)


def blocks(pattern: tuple[tuple[int, int], ...], n_y: int, n_q: int) -> Structure:
    """The blocks of A's pattern (row, joint) pairs: joints of one block in increasing
    order, blocks ordered by their first joint. Joints that no row moves are in no block."""
    parent = list(range(n_q))

    def find(j: int) -> int:
        while parent[j] != j:
            parent[j] = parent[parent[j]]
            j = parent[j]
        return j

    by_row: dict[int, list[int]] = {}
    for i, j in pattern:
        by_row.setdefault(i, []).append(j)
    for js in by_row.values():
        for j in js[1:]:
            a, b = find(js[0]), find(j)
            if a != b:
                parent[max(a, b)] = min(a, b)
    moved = {j for js in by_row.values() for j in js}
    comp: dict[int, list[int]] = {}
    for j in sorted(moved):
        comp.setdefault(find(j), []).append(j)
    rows_of: dict[int, list[int]] = {root: [] for root in comp}
    for i in range(n_y):
        if i in by_row:
            rows_of[find(by_row[i][0])].append(i)
    out = tuple(Block(tuple(js), tuple(rows_of[root])) for root, js in
                sorted(comp.items(), key=lambda kv: kv[1][0]))
    return Structure(out, tuple(i for i in range(n_y) if i not in by_row))
