"""Every lane left passable: the generator's rule, applied once the trees are drawn.

World ENU, metres. Tree row ``j`` faces lane ``j`` on its left (+y) and lane ``j − 1`` on its
right. Everything solid is measured as the simulator measures it (`world.lanes`), at every flight
height (`lanes.FLIGHT_HEIGHTS`: 1.6–2.0 m, each ± the hull's half height). With ``gap`` the
orchard's ``min_gap`` (`lanes.LANE_CLEARANCE`, 1.6 m, by default):

1. **Without protruding branches the centred corridor is free.** Every canopy lobe, trunk and
   other branch stays at least ``gap / 2`` from the centre line of each lane it faces, so a drone
   on the centre line, flying straight, has at least ``gap / 2 − HULL_RADIUS`` (0.5 m, the
   pilot's side take-over margin) to each side. A lobe that reaches further is narrowed (its
   horizontal semi-axes scaled down; a lobe whose centre lies in the corridor is moved back
   towards its row first); a branch that reaches further has its tip pulled back along y.
2. **Protruding branches still force turns, and leave the gap.** A protruding branch (and the
   leaf tuft at its tip) may reach into the corridor, but the lane's free gap stays at least
   ``gap``: at every station x along the lane, the free interval across it (hull included; as
   the simulator bounds it, each solid bounding the side its tree row stands on, so there is
   one interval per station) is at least ``gap`` wide (`lanes.narrowest_gap`, the minimum over x,
   computed exactly). A branch that would leave less has its tip pulled back along y towards
   its tree until it leaves ``gap``; one that cannot (its base is already too close) is
   removed. So where a branch protrudes the drone must turn aside, and there is always room to.

Nothing here is random: the same trees give the same orchard.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.world.lanes import (
    FLIGHT_HEIGHTS,
    TRUNK_TOP_EXTRA,
    capsule_circles,
    circles_by_tree,
    edge_gaps,
    ellipsoid_radii,
    lane_sides,
    narrowest_gap,
    obstacle_circles,
    pair_gaps,
)
from orchardnav.world.spec import Branch, Canopy, Tree

SPARE = 1e-3
"""The rule is kept with this much to spare, m, so that rounding the spec to 0.1 mm cannot break
it."""
MIN_LOBE_RADIUS = 0.05
"""A narrowed canopy lobe keeps at least this horizontal semi-axis, m."""
_RETRACT_TRIES = 8
_VERIFY_ROUNDS = 4

Deficit = Callable[[np.ndarray], np.ndarray]
"""``(M, 6)`` circles of one branch → ``(M,)`` how far each must move back towards the branch's
start, along y, m (≤ 0: none; ``inf``: moving back cannot help)."""


def _floor4(v: float) -> float:
    return math.floor(v * 1e4) / 1e4


def _toward(v: float, start: float) -> float:
    """``v`` rounded to 0.1 mm towards ``start``."""
    return math.floor(v * 1e4) / 1e4 if v > start else math.ceil(v * 1e4) / 1e4


def _corridor(row: int, row_spacing: float, n_tree_rows: int, gap: float) -> tuple[float, float]:
    """(lowest, highest) world y that tree row ``row``'s solids may reach, m (±inf: no lane)."""
    half = gap / 2 + SPARE
    lo = (row - 0.5) * row_spacing + half if row >= 1 else -math.inf
    hi = (row + 0.5) * row_spacing - half if row <= n_tree_rows - 2 else math.inf
    return lo, hi


def branch_circles(tree: Tree, index: int) -> np.ndarray:
    """``(M, 6)`` circles [x, y, radius, tree_row_y, −, t] of branch ``index`` of ``tree`` at the
    flight heights, with its leaf tuft (``t`` = 1) if it protrudes."""
    b = tree.branches[index]
    caps = np.array([[*b.start, *b.end, b.radius, tree.base[1]]])
    circles = capsule_circles(caps, FLIGHT_HEIGHTS)
    if b.protruding:
        tufts = [c for c in tree.canopies if c.center == b.end]
        if tufts:
            c = tufts[0]
            r = float(ellipsoid_radii(np.array([[*c.center, *c.radii, 0.0]]), FLIGHT_HEIGHTS).max())
            if r >= 0:
                circles = np.vstack([circles, [c.center[0], c.center[1], r, tree.base[1], 0.0, 1.0]])
    return circles


def _without_branch(tree: Tree, index: int) -> Tree:
    b = tree.branches[index]
    canopies = tuple(c for c in tree.canopies if not (b.protruding and c.center == b.end))
    branches = tree.branches[:index] + tree.branches[index + 1:]
    return dataclasses.replace(tree, branches=branches, canopies=canopies)


def _with_tip_y(tree: Tree, index: int, y: float) -> Tree:
    b = tree.branches[index]
    end = (b.end[0], y, b.end[2])
    canopies = tuple(
        Canopy(end, c.radii, c.rgba) if b.protruding and c.center == b.end else c for c in tree.canopies
    )
    branches = list(tree.branches)
    branches[index] = Branch(b.start, end, b.radius, b.protruding)
    return dataclasses.replace(tree, branches=tuple(branches), canopies=canopies)


def retract(tree: Tree, index: int, deficit: Deficit) -> tuple[Tree, bool]:
    """``tree`` with branch ``index``'s tip pulled back along y until ``deficit`` is met.

    Returns:
        (the tree, True) when the branch is kept (perhaps shorter); (the tree without the branch
        and its tuft, False) when pulling back cannot meet ``deficit``.
    """
    for _ in range(_RETRACT_TRIES):
        b = tree.branches[index]
        circles = branch_circles(tree, index)
        need = deficit(circles)
        bad = need > 1e-9  # met to float precision (the rule keeps SPARE besides)
        if not bad.any():
            return tree, True
        t = circles[bad, 5]
        span = b.end[1] - b.start[1]
        if (t <= 1e-9).any():
            break
        shift = float((need[bad] / t).max())
        if not shift < abs(span):
            break
        tree = _with_tip_y(tree, index, _toward(b.end[1] - math.copysign(shift, span), b.start[1]))
    return _without_branch(tree, index), False


def _corridor_deficit(lo: float, hi: float, travel: float) -> Deficit:
    """How far each circle must move back (against ``travel``, ±1 in y) to stay in [lo, hi]."""

    def need(c: np.ndarray) -> np.ndarray:
        over, under = c[:, 1] + c[:, 2] - hi, lo - (c[:, 1] - c[:, 2])
        if travel > 0:
            return np.where(under > 0, math.inf, over)
        if travel < 0:
            return np.where(over > 0, math.inf, under)
        return np.where(np.maximum(over, under) > 0, math.inf, -math.inf)

    return need


def _fit_lobe(c: Canopy, r: float, lo: float, hi: float) -> Canopy:
    """Canopy ``c``, whose circle at flight heights is ``r`` wide at most, narrowed (and moved back
    in y if need be) to stay in [lo, hi]."""
    scale = r / max(c.radii[0], c.radii[1])  # the lobe's widest cut at flight heights, over its widest
    keep = MIN_LOBE_RADIUS * scale
    y = c.center[1]
    if y > hi - keep:
        y = math.floor((hi - keep) * 1e4) / 1e4
    elif y < lo + keep:
        y = math.ceil((lo + keep) * 1e4) / 1e4
    f = min(1.0, min(hi - y, y - lo) / r)
    radii = (_floor4(c.radii[0] * f), _floor4(c.radii[1] * f), c.radii[2])
    return Canopy((c.center[0], y, c.center[2]), radii, c.rgba)


def fit_corridors(trees: list[Tree], row_spacing: float, n_tree_rows: int, gap: float) -> list[Tree]:
    """``trees`` with every solid but the protruding branches (and their tufts) out of the
    centred corridors of the lanes each tree faces (rule 1).

    Raises:
        OrchardNavError: a trunk itself is in a corridor (``gap`` too wide for the rows).
    """
    bounds = [_corridor(t.row, row_spacing, n_tree_rows, gap) for t in trees]
    lo_of, hi_of = (np.array(v) for v in zip(*bounds, strict=True)) if trees else (np.zeros(0), np.zeros(0))
    # Canopy lobes (not tufts), all at once: (tree, lobe) → its widest circle at flight heights.
    lobes = [(k, j) for k, t in enumerate(trees) for j, c in enumerate(t.canopies)
             if not (t.branches and c.center in {b.end for b in t.branches if b.protruding})]
    trees = list(trees)
    if lobes:
        ell = np.array([[*trees[k].canopies[j].center, *trees[k].canopies[j].radii, 0.0] for k, j in lobes])
        owner = np.array([k for k, _ in lobes])
        r = ellipsoid_radii(ell, FLIGHT_HEIGHTS).max(axis=1)
        wide = (r >= 0) & ((ell[:, 1] + r > hi_of[owner]) | (ell[:, 1] - r < lo_of[owner]))
        for i in np.flatnonzero(wide):
            k, j = lobes[i]
            c = trees[k].canopies
            fitted = _fit_lobe(c[j], float(r[i]), *bounds[k])
            trees[k] = dataclasses.replace(trees[k], canopies=c[:j] + (fitted,) + c[j + 1:])
    # Trunks and the other branches, all at once (protruding ones are rule 2's).
    pieces = [(k, -1) for k in range(len(trees))]
    pieces += [(k, i) for k, t in enumerate(trees) for i, b in enumerate(t.branches) if not b.protruding]
    caps = []
    for k, i in pieces:
        t = trees[k]
        if i < 0:
            caps.append((t.base[0], t.base[1], 0.0, t.top[0], t.top[1], t.top[2] + TRUNK_TOP_EXTRA,
                         t.trunk_radius, 0.0))
        else:
            b = t.branches[i]
            caps.append((*b.start, *b.end, b.radius, 0.0))
    cc = capsule_circles(np.array(caps).reshape(-1, 8), FLIGHT_HEIGHTS)
    piece = cc[:, 4].astype(int)
    owner = np.array([k for k, _ in pieces], dtype=int)[piece]
    out = (cc[:, 1] + cc[:, 2] > hi_of[owner]) | (cc[:, 1] - cc[:, 2] < lo_of[owner])
    for p in sorted(set(piece[out].tolist()), key=lambda q: (pieces[q][0], -pieces[q][1])):
        k, i = pieces[p]  # per tree from its last branch, so earlier indices stay valid
        t = trees[k]
        if i < 0:
            raise OrchardNavError(
                f"min_gap {gap} m leaves no room for the trunk of tree {t.index} of row {t.row} "
                f"(at y {t.base[1]} m, rows {row_spacing} m apart)"
            )
        span = t.branches[i].end[1] - t.branches[i].start[1]
        lo, hi = bounds[k]
        trees[k], _ = retract(t, i, _corridor_deficit(lo, hi, 0.0 if span == 0 else math.copysign(1.0, span)))
    return trees


class _Lanes:
    """The orchard's trees and, per tree, its circles at the flight heights (kept up to date)."""

    def __init__(self, trees: list[Tree], row_spacing: float, n_tree_rows: int, gap: float) -> None:
        self.trees = trees
        self.row_spacing, self.n_tree_rows, self.gap = row_spacing, n_tree_rows, gap
        self.circles = circles_by_tree(trees)
        self.rows: dict[int, list[int]] = {}
        for k, t in enumerate(trees):
            self.rows.setdefault(t.row, []).append(k)

    def set(self, k: int, tree: Tree) -> None:
        self.trees[k] = tree
        self.circles[k] = obstacle_circles([tree])

    def row_circles(self, row: int) -> np.ndarray:
        parts = [self.circles[k] for k in self.rows.get(row, [])]
        return np.concatenate(parts) if parts else np.zeros((0, 4))

    def narrowest(self, lane: int) -> float:
        circles = np.concatenate([self.row_circles(lane), self.row_circles(lane + 1)])
        return narrowest_gap(circles, (lane + 0.5) * self.row_spacing, self.row_spacing / 2)

    def cut_protrusions(self, lane: int) -> None:
        """Rule 2 for ``lane``: each branch protruding into it leaves the gap."""
        lane_y, half = (lane + 0.5) * self.row_spacing, self.row_spacing / 2
        for row, into in ((lane, 1.0), (lane + 1, -1.0)):
            for k in self.rows.get(row, []):
                i = 0
                while i < len(self.trees[k].branches):
                    b = self.trees[k].branches[i]
                    if b.protruding and (b.end[1] - b.start[1]) * into > 0:
                        opposite = self.row_circles(lane + 1 if into > 0 else lane)
                        deficit = self._gap_deficit(opposite, lane_y, half, into)
                        tree, kept = retract(self.trees[k], i, deficit)
                        self.set(k, tree)
                        i += kept
                    else:
                        i += 1

    def _gap_deficit(self, opposite: np.ndarray, lane_y: float, half: float, into: float) -> Deficit:
        """How far each circle of a branch growing ``into`` the lane (±1 in y) must move back
        for the lane to keep its gap against ``opposite`` (the circles of the facing row)."""
        target = self.gap + SPARE
        left, right = lane_sides(opposite, lane_y, half)

        def need(c: np.ndarray) -> np.ndarray:
            out = np.full(len(c), -math.inf)
            if into < 0:  # the branch grows from the lane's left row
                binding = c[:, 1] - c[:, 2] < lane_y + half
                p = c[binding]
                g = edge_gaps(p, lane_y - half, 1.0)
                if len(right) and len(p):
                    g = np.minimum(g, pair_gaps(p, right).min(axis=1))
            else:
                binding = c[:, 1] + c[:, 2] > lane_y - half
                p = c[binding]
                g = edge_gaps(p, lane_y + half, -1.0)
                if len(left) and len(p):
                    g = np.minimum(g, pair_gaps(left, p).min(axis=0))
            out[binding] = target - g
            return out

        return need

    def drop_protrusions(self, lane: int) -> None:
        """Remove every protruding branch (and its tuft) of the two rows beside ``lane``."""
        for row in (lane, lane + 1):
            for k in self.rows.get(row, []):
                tree = self.trees[k]
                for i in reversed(range(len(tree.branches))):
                    if tree.branches[i].protruding:
                        tree = _without_branch(tree, i)
                self.set(k, tree)


def open_lanes(trees: list[Tree], row_spacing: float, n_tree_rows: int, gap: float) -> list[Tree]:
    """``trees`` made to keep the module's rule in every lane: lobes narrowed, branches cut back.

    Args:
        trees: the drawn trees (world ENU, m), rows ``0 … n_tree_rows − 1``.
        row_spacing: m.  n_tree_rows: tree rows in the block.
        gap: the narrowest free gap to leave, m (`lanes.LANE_CLEARANCE` by default).

    Raises:
        OrchardNavError: ``gap`` leaves no room for a trunk.
    """
    lanes = _Lanes(fit_corridors(trees, row_spacing, n_tree_rows, gap), row_spacing, n_tree_rows, gap)
    todo = list(range(n_tree_rows - 1))
    for _ in range(_VERIFY_ROUNDS):
        for lane in todo:
            lanes.cut_protrusions(lane)
        # Cutting back a branch into one lane moves it towards the lane behind its tree: check all.
        todo = [lane for lane in range(n_tree_rows - 1) if lanes.narrowest(lane) < gap]
        if not todo:
            return lanes.trees
    for lane in todo:  # not seen in practice; rule 1 alone keeps the gap
        lanes.drop_protrusions(lane)
    return lanes.trees
