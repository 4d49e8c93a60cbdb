"""Pure pursuit along a planned path: the yaw rate that steers the drone at its forward speed
towards a point ``lookahead_m`` ahead on the path (what an autopilot's position controller
does with a waypoint leg; onboard the legs go out as position setpoints instead)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orchardnav.sim.geometry import wrap_angle


@dataclass(frozen=True)
class FollowConfig:
    """Pure-pursuit settings."""

    lookahead_m: float = 1.5
    """Distance ahead on the path of the point steered to, m."""
    max_yaw_rate_deg: float = 45.0
    """Largest yaw rate, °/s (the policy's limit)."""
    reached_m: float = 0.5
    """The path is done within this of its last waypoint, m."""

    def __post_init__(self) -> None:
        if not (self.lookahead_m > 0 and self.max_yaw_rate_deg > 0 and self.reached_m > 0):
            raise ValueError(f"follow settings must be positive, got {self}")


def path_done(path: np.ndarray, xy: np.ndarray, reached_m: float) -> bool:
    """Whether a drone at ``xy`` (2,) has reached the end of ``path`` (K, 2): within
    ``reached_m`` of its last waypoint, or past it (beyond the last segment's end, within a
    lookahead of the line), so that it never circles a point it missed."""
    end, before = path[-1], path[-2]
    d = np.asarray(xy, dtype=np.float64)[:2] - end
    if math.hypot(*d) <= reached_m:
        return True
    u = (end - before) / max(float(np.linalg.norm(end - before)), 1e-9)
    along, across = float(d @ u), abs(float(d[0] * u[1] - d[1] * u[0]))
    return along >= 0.0 and across <= 4.0 * reached_m


class PathFollower:
    """Follows (K, 2) world x, y waypoints from the one nearest the drone onwards.

    Args:
        path: (K, 2) waypoints, m, K ≥ 2.
        cfg: settings.
    """

    def __init__(self, path: np.ndarray, cfg: FollowConfig | None = None) -> None:
        path = np.asarray(path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2 or not np.isfinite(path).all():
            raise ValueError(f"path must be (K ≥ 2, 2) finite waypoints, got shape {path.shape}")
        self.path = path
        self.cfg = cfg or FollowConfig()
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        self._s = np.concatenate([[0.0], np.cumsum(seg)])  # (K,) arc length at each waypoint
        self._i = 0  # the nearest waypoint so far (never goes back)

    def done(self, xy: np.ndarray) -> bool:
        """Whether the drone at ``xy`` (2,) has reached the path's end (`path_done`)."""
        return path_done(self.path, xy, self.cfg.reached_m)

    def carrot(self, xy: np.ndarray) -> int:
        """Index of the waypoint ``lookahead_m`` along the path past the one nearest ``xy`` (2,);
        the nearest is searched ahead of the last one only (a turn passes near itself)."""
        xy = np.asarray(xy, dtype=np.float64)[:2]
        window = self.path[self._i:self._i + 40]
        self._i += int(np.argmin(np.linalg.norm(window - xy, axis=1)))
        goal_s = self._s[self._i] + self.cfg.lookahead_m
        return min(int(np.searchsorted(self._s, goal_s)), len(self.path) - 1)

    def yaw_rate(self, xy: np.ndarray, yaw: float, speed: float) -> float:
        """rad/s (+ left) for a drone at ``xy`` (2,) world, heading ``yaw`` rad, at ``speed`` m/s."""
        xy = np.asarray(xy, dtype=np.float64)[:2]
        dx, dy = self.path[self.carrot(xy)] - xy
        alpha = wrap_angle(math.atan2(dy, dx) - yaw)
        dist = max(math.hypot(dx, dy), 1e-3)
        rate = 2.0 * max(speed, 0.1) * math.sin(alpha) / dist
        if abs(alpha) > math.pi / 2:  # the goal is behind: turn on the spot towards it
            rate = math.copysign(math.inf, alpha)
        limit = math.radians(self.cfg.max_yaw_rate_deg)
        return max(-limit, min(limit, rate))
