"""The free gap of each flight lane, measured exactly as the simulator's geometry measures it.

World ENU, metres (the frame of `world.spec`). The simulator (`sim/geometry.py`,
`ObstacleField` and `corridor_bounds`) reduces everything solid at the drone's height to
horizontal circles ``[x, y, radius, tree_row_y]``: a canopy ellipsoid cut within the hull's half
height of that height (a circle of its larger horizontal semi-axis, scaled), trunks and
branches as capsules sampled along their length. Each circle bounds the side of the lane its
tree row stands on, and the tree-row lines bound the lane. World sits below sim and cannot
import it, so the derivation is repeated here, operation for operation, and a test holds the two
equal.

The **free gap** of a lane at station x is the width across the lane that the hull's disc can
use: ``left(x) − right(x) + 2·HULL_RADIUS``, where ``[right(x), left(x)]`` is the interval the
simulator leaves for the drone's centre there. A drone centred in that gap has
``(gap − 2·HULL_RADIUS) / 2`` of free space to each side, the `RowState` margins the pilot
watches, so a gap of at least `LANE_CLEARANCE` lets it pass without a take-over. The narrowest
gap of a lane is the minimum over every x, computed exactly (not sampled): the interval's
bounds are envelopes of circle arcs, and the narrowest point between a left circle i and a right
circle j (centres ``(a, y_i)``, ``(b, y_j)``, radii grown by the hull ``R_i``, ``R_j``) is where
the two grown discs would touch, ``y_i − y_j − sqrt((R_i + R_j)² − (a − b)²)``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from orchardnav.world.spec import OrchardSpec, Tree

HULL_RADIUS = 0.3
"""Radius of the drone's collision cylinder, m (a copy of `sim/constants.py` COLLISION_RADIUS)."""
HULL_HALF_HEIGHT = 0.06
"""Half height of the drone's collision cylinder, m (`sim/constants.py` COLLISION_HALF_HEIGHT)."""
SIDE_TAKEOVER = 0.5
"""The pilot takes over when the free space to a side of the hull drops under this, m (a copy of
`pilot/intervention.py` InterventionConfig.side_takeover)."""
LANE_CLEARANCE = 2 * HULL_RADIUS + 2 * SIDE_TAKEOVER
"""Narrowest free gap the generator leaves in every lane at flight heights, m (1.6): the hull's
width and the side take-over margin on both sides, so that a drone centred in the gap, flying
straight, gives the pilot no reason to take over."""
HEIGHT_RANGE = (1.6, 2.0)
"""Height setpoints accepted, m (paper, Sec. 4.1: the drone flies 1.6–2.0 m above the ground)."""
HEIGHT_BIN = 0.05
"""The simulator derives obstacles per height bin of this size, m (`sim/geometry.py`
ObstacleField's default ``height_bin``)."""
FLIGHT_HEIGHTS: tuple[float, ...] = tuple(
    k * HEIGHT_BIN
    for k in range(round(HEIGHT_RANGE[0] / HEIGHT_BIN), round(HEIGHT_RANGE[1] / HEIGHT_BIN) + 1)
)
"""The bins a drone in `HEIGHT_RANGE` is seen at (1.60, 1.65, … 2.00 m): every flight height,
each with the hull's half height above and below it."""
TRUNK_TOP_EXTRA = 0.3
"""The simulator's trunk capsule runs this far above the trunk top, into the canopy, m."""
CAPSULE_Z_SLACK = 0.05
"""A capsule sample counts at a height within its radius, the hull's half height and this, m (the
simulator's allowance for the height bin)."""


def tuft_centres(tree: Tree) -> set[tuple[float, float, float]]:
    """Centres of the leaf tufts at the tips of ``tree``'s protruding branches (world ENU, m)."""
    return {b.end for b in tree.branches if b.protruding}


def solid_arrays(trees: Iterable[Tree], protruding: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoids ``(E, 8)`` [cx, cy, cz, rx, ry, rz, tree_row_y, tree] and capsules ``(K, 9)``
    [x0, y0, z0, x1, y1, z1, radius, tree_row_y, tree] of ``trees``, as `ObstacleField` lists
    them (``tree``: the tree's position in ``trees``).

    ``protruding=False`` leaves out protruding branches and their leaf tufts.
    """
    ell, caps = [], []
    for k, tree in enumerate(trees):
        row_y = tree.base[1]
        caps.append((tree.base[0], row_y, 0.0, tree.top[0], tree.top[1], tree.top[2] + TRUNK_TOP_EXTRA,
                     tree.trunk_radius, row_y, k))
        tufts = set() if protruding else tuft_centres(tree)
        ell.extend((*c.center, *c.radii, row_y, k) for c in tree.canopies if c.center not in tufts)
        caps.extend(
            (*b.start, *b.end, b.radius, row_y, k) for b in tree.branches if protruding or not b.protruding
        )
    return np.array(ell, dtype=float).reshape(-1, 8), np.array(caps, dtype=float).reshape(-1, 9)


def ellipsoid_radii(ell: np.ndarray, heights: Sequence[float]) -> np.ndarray:
    """``(E, H)`` radius of each ellipsoid's circle at each height, m (−1: not at that height)."""
    z = np.asarray(heights, dtype=float)[None, :]
    dz = np.maximum(np.abs(z - ell[:, 2:3]) - HULL_HALF_HEIGHT, 0.0) / ell[:, 5:6]
    scale = np.sqrt(np.clip(1.0 - dz**2, 0.0, 1.0))
    return np.where(dz < 1.0, np.maximum(ell[:, 3:4], ell[:, 4:5]) * scale, -1.0)


def capsule_circles(caps: np.ndarray, heights: Sequence[float]) -> np.ndarray:
    """``(M, 6)`` circles [x, y, radius, tree_row_y, capsule index, t] of ``caps`` at any of
    ``heights``, m (``t`` in [0, 1]: where along the capsule, from its start).

    At one height these are `ObstacleField.circles_at`'s samples exactly (``n`` points evenly
    along each capsule, as ``np.linspace`` spaces them); over several, their union (a sample seen
    at more than one height is listed once).
    """
    if not len(caps):
        return np.zeros((0, 6))
    x0, y0, z0, x1, y1, z1, rad, row_y = caps.T
    zc = np.asarray(heights, dtype=float)
    n = np.maximum(2, (np.hypot(x1 - x0, y1 - y0) / np.maximum(rad, 0.05)).astype(int) + 2)  # (K,)
    cap = np.repeat(np.arange(len(caps)), n)  # (S,)
    first = np.cumsum(n) - n
    k = np.arange(cap.size) - first[cap]
    t = k * (1.0 / (n[cap] - 1))
    t[k == n[cap] - 1] = 1.0
    zs = z0[cap] + t * (z1[cap] - z0[cap])
    near = rad[cap] + HULL_HALF_HEIGHT + CAPSULE_Z_SLACK  # (S,)
    hit = np.abs(zs[:, None] - zc[None, :]) < near[:, None]  # (S, H)
    seen = hit.any(axis=1)
    s = cap[seen]
    samples = np.column_stack([x0[s] + t[seen] * (x1[s] - x0[s]), y0[s] + t[seen] * (y1[s] - y0[s]), rad[s],
                               row_y[s], s, t[seen]])
    # A near-vertical capsule (a trunk) crosses a height between its samples.
    missed = ~np.logical_or.reduceat(hit, first, axis=0)  # (K, H)
    lo, hi = np.minimum(z0, z1) - rad, np.maximum(z0, z1) + rad
    cross = missed & (lo[:, None] <= zc) & (zc <= hi[:, None]) & (np.abs(z1 - z0) > 1e-6)[:, None]
    ci, hi_ = np.nonzero(cross)
    tt = np.clip((zc[hi_] - z0[ci]) / (z1[ci] - z0[ci]), 0.0, 1.0)
    crossing = np.column_stack([x0[ci] + tt * (x1[ci] - x0[ci]), y0[ci] + tt * (y1[ci] - y0[ci]), rad[ci],
                                row_y[ci], ci, tt])
    return np.concatenate([samples, crossing])


def _circles(trees: Sequence[Tree], heights: Sequence[float], protruding: bool) -> np.ndarray:
    """``(M, 5)`` circles [x, y, radius, tree_row_y, tree] (see `obstacle_circles`)."""
    ell, caps = solid_arrays(trees, protruding)
    r = ellipsoid_radii(ell, heights).max(axis=1) if len(ell) else np.zeros(0)
    seen = r >= 0
    canopies = np.column_stack([ell[seen, 0], ell[seen, 1], r[seen], ell[seen, 6], ell[seen, 7]])
    capsules = capsule_circles(caps[:, :8], heights)
    owners = caps[capsules[:, 4].astype(int), 8] if len(capsules) else np.zeros(0)
    return np.concatenate([canopies, np.column_stack([capsules[:, :4], owners])])


def obstacle_circles(trees: Sequence[Tree], heights: Sequence[float] = FLIGHT_HEIGHTS,
                     protruding: bool = True) -> np.ndarray:
    """``(M, 4)`` circles [x, y, radius, tree_row_y] of everything solid at any of ``heights``, m.

    At one height (a bin centre) this is `ObstacleField.circles_at` of the same trees (up to
    order); over several it is their union, a canopy at its widest. ``protruding=False`` leaves
    out protruding branches and their tufts.
    """
    return _circles(trees, heights, protruding)[:, :4]


def circles_by_tree(trees: Sequence[Tree], heights: Sequence[float] = FLIGHT_HEIGHTS) -> list[np.ndarray]:
    """`obstacle_circles` of each tree of ``trees`` on its own, (M_k, 4) each, computed at once."""
    c = _circles(trees, heights, True)
    c = c[np.argsort(c[:, 4], kind="stable")]
    cuts = np.searchsorted(c[:, 4], np.arange(1, len(trees)))
    return [part[:, :4] for part in np.split(c, cuts)]


def lane_sides(circles: np.ndarray, lane_y: float, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """The circles (M, 4) that can bound lane ``lane_y``: (left ones, right ones).

    A circle bounds the side its tree row stands on; one that stays behind the tree-row line
    (grown by the hull) never binds and is left out.
    """
    reach = circles[:, 2] + HULL_RADIUS
    on_left = circles[:, 3] > lane_y
    left = circles[on_left & (circles[:, 1] - reach < lane_y + half_width - HULL_RADIUS)]
    right = circles[~on_left & (circles[:, 1] + reach > lane_y - half_width + HULL_RADIUS)]
    return left, right


def pair_gaps(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``(L, R)`` narrowest free gap (hull included) between each left and each right circle, m.

    ``inf`` for a pair that never shares a station x. Circles (·, ≥ 3): [x, y, radius, …].
    """
    big_r = left[:, None, 2] + right[None, :, 2] + 2 * HULL_RADIUS  # (L, R)
    dx = left[:, None, 0] - right[None, :, 0]
    overlap = np.abs(dx) < big_r
    touch = np.sqrt(np.maximum(big_r**2 - dx**2, 0.0))
    gap = left[:, None, 1] - right[None, :, 1] - touch + 2 * HULL_RADIUS
    return np.where(overlap, gap, np.inf)


def edge_gaps(circles: np.ndarray, edge_y: float, side: float) -> np.ndarray:
    """``(M,)`` narrowest free gap between each circle and the tree-row line ``edge_y`` facing it,
    m; ``side`` is +1 for circles bounding the lane's left (the edge is on the right), −1 else."""
    return side * (circles[:, 1] - edge_y) - circles[:, 2]


def narrowest_gap(circles: np.ndarray, lane_y: float, half_width: float) -> float:
    """The narrowest free gap (hull included) of lane ``lane_y`` over every station x, m.

    Args:
        circles: (M, ≥ 4) [x, y, radius, tree_row_y] at one height (or a union of heights).
        lane_y: world y of the lane's centre line, m.
        half_width: half the row spacing, m (the tree-row lines bound the lane).

    Returns:
        ``min over x of left(x) − right(x) + 2·HULL_RADIUS``, with ``[right, left]`` as the
        simulator's `corridor_bounds` gives it: the row spacing where nothing intrudes.
    """
    left, right = lane_sides(circles, lane_y, half_width)
    best = 2.0 * half_width
    if len(left):
        best = min(best, float(edge_gaps(left, lane_y - half_width, 1.0).min()))
    if len(right):
        best = min(best, float(edge_gaps(right, lane_y + half_width, -1.0).min()))
    if len(left) and len(right):
        right = right[np.argsort(right[:, 0])]
        reach = left[:, 2] + right[:, 2].max() + 2 * HULL_RADIUS
        lo = np.searchsorted(right[:, 0], left[:, 0] - reach)
        hi = np.searchsorted(right[:, 0], left[:, 0] + reach)
        counts = hi - lo
        if counts.sum():
            li = np.repeat(np.arange(len(left)), counts)  # (P,) pairs that may share a station
            ri = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts - lo, counts)
            a, b = left[li], right[ri]
            big_r = a[:, 2] + b[:, 2] + 2 * HULL_RADIUS
            dx = a[:, 0] - b[:, 0]
            ok = np.abs(dx) < big_r
            if ok.any():
                gap = a[ok, 1] - b[ok, 1] - np.sqrt(big_r[ok] ** 2 - dx[ok] ** 2) + 2 * HULL_RADIUS
                best = min(best, float(gap.min()))
    return best


def centre_margin(circles: np.ndarray, lane_y: float, half_width: float) -> float:
    """Smallest free space to a side of the hull of a drone on the lane's centre line, over x, m.

    The `RowState` ``left_margin``/``right_margin`` the pilot watches, at its minimum along the
    lane. Circles as `narrowest_gap`.
    """
    left, right = lane_sides(circles, lane_y, half_width)
    best = half_width - HULL_RADIUS
    if len(left):
        best = min(best, float((left[:, 1] - left[:, 2] - lane_y).min()) - HULL_RADIUS)
    if len(right):
        best = min(best, float((lane_y - right[:, 1] - right[:, 2]).min()) - HULL_RADIUS)
    return best


def lane_gaps(spec: OrchardSpec, heights: Sequence[float] = FLIGHT_HEIGHTS) -> tuple[float, ...]:
    """The narrowest free gap of each lane of ``spec`` over ``heights`` (each as the simulator
    sees it, the narrowest of them), m; one per flight row."""
    per_height = [obstacle_circles(spec.trees, (z,)) for z in heights]
    half = spec.row_spacing / 2
    return tuple(
        min(narrowest_gap(c, spec.lane_center_y(lane), half) for c in per_height)
        for lane in range(spec.n_lanes)
    )
