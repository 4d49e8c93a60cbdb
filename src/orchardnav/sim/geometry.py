"""Privileged geometry for the simulated pilot and for metrics: the row frame and obstacles.

Obstacles are reduced to horizontal circles at the drone's height: canopy ellipsoids cut at
that height, trunks, and branch capsules sampled along their length. World ENU, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orchardnav.sim import constants as C
from orchardnav.world.spec import OrchardSpec


@dataclass(frozen=True)
class RowState:
    """Where the drone is relative to its row and the obstacles, one tick.

    Attributes:
        progress: x along the row from its first tree, m.
        lateral_offset: y from the lane centre line, m (positive left).
        heading_error: yaw relative to the row direction, rad (positive left), in (−π, π].
        obstacle_ahead: distance along the heading to the first obstacle the drone's disc would
            hit, m (``inf`` if none within ``look_range``).
        clearance: distance from the drone's disc to the nearest obstacle, m (≤ 0 touching).
        left_margin: free space on the left at the drone's x, m; right_margin likewise.
        collided: the drone touched a tree or the ground this tick.
        path_clearance: the least clearance of the drone's disc along the path it will fly if
            it keeps its speed and turn (`path_clearance`) over `PATH_HORIZON_S`, m (``inf``:
            not computed, or no obstacle near): what a watching person anticipates.
    """

    progress: float
    lateral_offset: float
    heading_error: float
    obstacle_ahead: float
    clearance: float
    left_margin: float
    right_margin: float
    collided: bool
    path_clearance: float = math.inf

    def as_dict(self) -> dict[str, float | bool]:
        """Plain values for ``info`` dicts and logs."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def wrap_angle(a: float) -> float:
    """Angle wrapped into (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


class ObstacleField:
    """All tree geometry of an orchard, queryable as circles at a height.

    Args:
        spec: the orchard.
        height_bin: circles are cached per height bin of this size, m.
    """

    def __init__(self, spec: OrchardSpec, height_bin: float = 0.05) -> None:
        self.spec = spec
        self.height_bin = height_bin
        ell, caps = [], []
        for tree in spec.trees:
            caps.append(
                (
                    tree.base[0],
                    tree.base[1],
                    0.0,
                    tree.top[0],
                    tree.top[1],
                    tree.top[2] + 0.3,
                    tree.trunk_radius,
                    tree.base[1],
                )
            )
            for c in tree.canopies:
                ell.append((*c.center, *c.radii, tree.base[1]))
            for b in tree.branches:
                caps.append((*b.start, *b.end, b.radius, tree.base[1]))
        self._ell = np.array(ell, dtype=float).reshape(-1, 7)
        self._caps = np.array(caps, dtype=float).reshape(-1, 8)
        self._cache: dict[int, np.ndarray] = {}

    def circles_at(self, z: float) -> np.ndarray:
        """(M, 4) circles [x, y, radius, tree_row_y] of obstacles at height ``z`` (± the hull), m."""
        key = int(round(z / self.height_bin))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        zc = key * self.height_bin
        out = []
        e = self._ell
        if len(e):
            dz = np.maximum(np.abs(zc - e[:, 2]) - C.COLLISION_HALF_HEIGHT, 0.0) / e[:, 5]
            ok = dz < 1.0
            scale = np.sqrt(np.clip(1.0 - dz[ok] ** 2, 0.0, 1.0))
            r = np.maximum(e[ok, 3], e[ok, 4]) * scale
            out.append(np.column_stack([e[ok, 0], e[ok, 1], r, e[ok, 6]]))
        for x0, y0, z0, x1, y1, z1, rad, row_y in self._caps:
            n = max(2, int(math.hypot(x1 - x0, y1 - y0) / max(rad, 0.05)) + 2)
            t = np.linspace(0.0, 1.0, n)
            zs = z0 + t * (z1 - z0)
            ok = np.abs(zs - zc) < rad + C.COLLISION_HALF_HEIGHT + 0.05
            if not ok.any():
                # A near-vertical capsule (a trunk) crosses this height between samples.
                if min(z0, z1) - rad <= zc <= max(z0, z1) + rad and abs(z1 - z0) > 1e-6:
                    tt = np.clip((zc - z0) / (z1 - z0), 0.0, 1.0)
                    out.append(np.array([[x0 + tt * (x1 - x0), y0 + tt * (y1 - y0), rad, row_y]]))
                continue
            out.append(
                np.column_stack(
                    [
                        x0 + t[ok] * (x1 - x0),
                        y0 + t[ok] * (y1 - y0),
                        np.full(ok.sum(), rad),
                        np.full(ok.sum(), row_y),
                    ]
                )
            )
        circles = np.concatenate(out) if out else np.zeros((0, 4))
        circles = circles[np.argsort(circles[:, 0])]
        self._cache[key] = circles
        return circles

    def near(self, x: float, z: float, behind: float = 2.0, ahead: float = 12.0) -> np.ndarray:
        """Circles at height ``z`` with x in [x − behind, x + ahead] (sorted by x)."""
        c = self.circles_at(z)
        lo, hi = np.searchsorted(c[:, 0], [x - behind - 2.0, x + ahead + 2.0])
        return c[lo:hi]


def corridor_bounds(
    circles: np.ndarray, x: float, lane_y: float, half_width: float, margin: float = C.COLLISION_RADIUS
) -> tuple[float, float]:
    """Free lateral interval (right, left) world y at station ``x`` for the drone's centre, m.

    An obstacle limits the side its tree row stands on; the lane edges (the tree-row lines)
    bound it too.
    """
    left, right = lane_y + half_width - margin, lane_y - half_width + margin
    if len(circles):
        dx = np.abs(circles[:, 0] - x)
        reach = circles[:, 2] + margin
        ok = dx < reach
        if ok.any():
            c = circles[ok]
            half = np.sqrt(np.maximum(reach[ok] ** 2 - dx[ok] ** 2, 0.0))
            on_left = c[:, 3] > lane_y
            if on_left.any():
                left = min(left, float((c[on_left, 1] - half[on_left]).min()))
            if (~on_left).any():
                right = max(right, float((c[~on_left, 1] + half[~on_left]).max()))
    return right, left


def obstacle_ahead(
    circles: np.ndarray,
    pos: np.ndarray,
    yaw: float,
    look_range: float = 12.0,
    radius: float = C.COLLISION_RADIUS,
) -> float:
    """Distance along the heading until the drone's disc meets an obstacle circle, m (inf: none)."""
    if not len(circles):
        return math.inf
    d = circles[:, :2] - pos[:2]
    fwd = d[:, 0] * math.cos(yaw) + d[:, 1] * math.sin(yaw)
    side = -d[:, 0] * math.sin(yaw) + d[:, 1] * math.cos(yaw)
    r = circles[:, 2] + radius
    hit = (fwd > 0) & (np.abs(side) < r) & (fwd < look_range + r)
    if not hit.any():
        return math.inf
    along = fwd[hit] - np.sqrt(np.maximum(r[hit] ** 2 - side[hit] ** 2, 0.0))
    return float(max(0.0, along.min()))


PATH_HORIZON_S = 2.0
"""How far ahead a watching pilot sees the drone's path, s."""
PATH_STEP_S = 0.1
"""The predicted path's sampling, s."""


def predicted_path(pos: np.ndarray, vel_world: np.ndarray, yaw_rate: float,
                   horizon_s: float = PATH_HORIZON_S, step_s: float = PATH_STEP_S) -> np.ndarray:
    """(N, 2) world x, y, m, of a drone at ``pos`` (3,) m moving at ``vel_world`` (3,) m/s and
    turning at ``yaw_rate`` rad/s (+ left), its course turning with it, at ``step_s`` steps up
    to ``horizon_s`` (the first point: now)."""
    t = np.arange(0.0, horizon_s + 1e-9, step_s)
    vx, vy = float(vel_world[0]), float(vel_world[1])
    speed, course = math.hypot(vx, vy), math.atan2(vy, vx)
    if abs(yaw_rate) < 1e-6:
        dx, dy = speed * t * math.cos(course), speed * t * math.sin(course)
    else:
        r = speed / yaw_rate
        dx = r * (np.sin(course + yaw_rate * t) - math.sin(course))
        dy = r * (math.cos(course) - np.cos(course + yaw_rate * t))
    return np.stack([float(pos[0]) + dx, float(pos[1]) + dy], axis=1)


def path_clearance(circles: np.ndarray, path: np.ndarray, radius: float = C.COLLISION_RADIUS) -> float:
    """The least distance from the drone's disc to an obstacle circle along ``path`` (N, 2), m
    (inf: none near; ≤ 0: the path runs into one)."""
    if not len(circles) or not len(path):
        return math.inf
    d = np.hypot(circles[None, :, 0] - path[:, None, 0], circles[None, :, 1] - path[:, None, 1])
    return float((d - circles[None, :, 2] - radius).min())


def clearance(circles: np.ndarray, pos: np.ndarray, radius: float = C.COLLISION_RADIUS) -> float:
    """Distance from the drone's disc to the nearest obstacle circle, m (inf: none near)."""
    if not len(circles):
        return math.inf
    d = np.hypot(circles[:, 0] - pos[0], circles[:, 1] - pos[1]) - circles[:, 2] - radius
    return float(d.min())


@dataclass(frozen=True)
class LaneView:
    """The drone and the obstacles near it in the frame of its lane's flight direction.

    For a lane flown towards +x this is the world itself. For one flown towards −x it is the
    world turned by π about (``row_length / 2``, ``lane_y``), so every lane is flown towards +x
    along the same centre line: a proper rotation, so left stays left and a yaw rate keeps its
    sign (what the pilot and the row's geometry read, whichever way the drone flies the lane).

    Attributes:
        pos: (3,) m.  vel_world: (3,) m/s.  yaw: rad.  circles: (M, 4) as `ObstacleField.near`.
    """

    pos: np.ndarray
    vel_world: np.ndarray
    yaw: float
    circles: np.ndarray


def lane_view(field: ObstacleField, lane_y: float, pos: np.ndarray, vel_world: np.ndarray, yaw: float,
              direction: int = 1, behind: float = 2.0, ahead: float = 12.0) -> LaneView:
    """The `LaneView` of a drone at ``pos`` (3,) world ENU, ``vel_world`` (3,), heading ``yaw``
    (rad) flying lane ``lane_y`` towards +x (``direction`` 1) or −x (−1); obstacles from
    ``behind`` to ``ahead`` m along the flight direction."""
    x, z = float(pos[0]), float(pos[2])
    if direction == 1:
        return LaneView(np.asarray(pos), np.asarray(vel_world), float(yaw), field.near(x, z, behind, ahead))
    if direction != -1:
        raise ValueError(f"direction must be 1 or -1, got {direction}")
    length = field.spec.row_length
    c = field.near(x, z, behind=ahead, ahead=behind).copy()
    c[:, 0] = length - c[:, 0]
    c[:, 1] = 2.0 * lane_y - c[:, 1]
    c[:, 3] = 2.0 * lane_y - c[:, 3]
    p = np.array(pos, dtype=np.float64)
    p[:2] = (length - p[0], 2.0 * lane_y - p[1])
    v = np.array(vel_world, dtype=np.float64)
    v[:2] = -v[:2]
    return LaneView(p, v, wrap_angle(float(yaw) + math.pi), c[np.argsort(c[:, 0])])


def row_state(field: ObstacleField, lane_y: float, pos: np.ndarray, yaw: float, collided: bool,
              direction: int = 1, vel_world: np.ndarray | None = None, yaw_rate: float = 0.0) -> RowState:
    """The privileged geometry of a drone at ``pos`` (3,) world ENU with heading ``yaw`` (rad),
    flying lane ``lane_y`` towards +x (``direction`` 1) or −x (−1; in its `LaneView`, so
    ``progress`` counts from the row's far end); with ``vel_world`` (3,) m/s and ``yaw_rate``
    (rad/s, + left), the clearance along its predicted path too."""
    view = lane_view(field, lane_y, pos, np.zeros(3) if vel_world is None else vel_world, yaw, direction)
    pos, yaw, circles = view.pos, view.yaw, view.circles
    ahead = math.inf if vel_world is None else path_clearance(circles, predicted_path(pos, view.vel_world,
                                                                                      yaw_rate))
    right, left = corridor_bounds(circles, float(pos[0]), lane_y, field.spec.row_spacing / 2)
    return RowState(
        progress=float(pos[0]),
        lateral_offset=float(pos[1] - lane_y),
        heading_error=wrap_angle(yaw),
        obstacle_ahead=obstacle_ahead(circles, pos, yaw),
        clearance=clearance(circles, pos),
        left_margin=left - float(pos[1]),
        right_margin=float(pos[1]) - right,
        collided=collided,
        path_clearance=ahead,
    )
