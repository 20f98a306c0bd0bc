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

    @property
    def largest(self) -> Block | None:
        """The first of the blocks of the most joints: the one the fixed-size kernels serve."""
        return next((b for b in self.blocks if len(b.joints) == self.max_joints), None)

    def is_whole(self, n_y: int, n_q: int) -> bool:
        """One block holding every row and joint, in order: solved in place (BLK_WHOLE)."""
        return len(self.blocks) == 1 and self.blocks[0].rows == tuple(range(n_y)) \
            and self.blocks[0].joints == tuple(range(n_q))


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


def nominal_stack(structure: Structure, pattern: tuple[tuple[int, int], ...],
                  levels_of: list[int], in_play: list[bool]) -> tuple[tuple[int, ...], bool]:
    """The shape that the pinv's levels met exactly (``levels_met_exactly`` in
    ``csrc/levels_kernels.h``) takes on the first of the largest blocks at the spec's own
    settings, for the kernel compiled at those sizes (``csrc/levels_exact_nominal.c``): the
    rows per level of the levels stacked (the rows in play, by level, but the last level with
    rows where each of its rows is on one joint and together they cover the block: the
    posture) and whether that posture is there. ``((), False)`` where the runtime would not
    take the path: fewer than two levels with rows, a first level that fills the block, or
    more stacked rows than joints. ``levels_of``: per output row its level index;
    ``in_play``: whether it is a row of the problem at the nominal configuration (an equality
    or rate row of positive weight, an inequality row there violated)."""
    block = structure.largest
    if block is None:
        return (), False
    n = len(block.joints)
    by_level: dict[int, list[int]] = {}
    for i in block.rows:
        if in_play[i]:
            by_level.setdefault(levels_of[i], []).append(i)
    levels = sorted(by_level)
    if len(levels) < 2 or len(by_level[levels[0]]) >= n:
        return (), False
    joints_of: dict[int, set[int]] = {}
    for i, j in pattern:
        joints_of.setdefault(i, set()).add(j)
    last = by_level[levels[-1]]
    posture = (all(len(joints_of.get(i, ())) == 1 for i in last)
               and set().union(*(joints_of[i] for i in last)) == set(block.joints))
    stacked = tuple(len(by_level[lv]) for lv in (levels[:-1] if posture else levels))
    if sum(stacked) > n or (posture and sum(stacked) >= n):
        return (), False
    return stacked, posture


def nominal_first_square(structure: Structure, levels_of: list[int],
                         in_play: list[bool]) -> bool:
    """Whether the first level with rows in play fills the first of the largest blocks (as
    many rows as joints) at the spec's own settings: the square first level that
    ``csrc/levels_fixed.c`` compiles unrolled at the block's size (each arm's pose of N arms).
    Without it that unit compiles nothing, and a first level that becomes square at run time
    is levels.c's."""
    block = structure.largest
    rows = [i for i in block.rows if in_play[i]] if block is not None else []
    if not rows:
        return False
    first = min(levels_of[i] for i in rows)
    return sum(levels_of[i] == first for i in rows) == len(block.joints)
