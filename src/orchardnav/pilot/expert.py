"""The simulated expert: steers like a skilled pilot who sees the true state and the trees.

Pure functions of explicit inputs (the privileged geometry), so it is testable without MuJoCo.
It follows a line: the middle of the free space a few metres ahead (around protruding
branches, back to the lane centre) is the line to hold, and the law (`line_following_rate`)
turns the nose towards it with a lookahead that scales with the speed, so a recovery takes the
same time at every speed and comes in damped, without swinging past the line. A steady side
force (the airframe's imbalance, a wind) is the cascaded control's to hold (its lateral
integral, `sim.control`), so the nose points along the course and no crab is steered for.

Frames: the lane's (`sim.geometry.LaneView`): x along the lane (the flight direction), y left,
yaw and yaw rate positive to the left (REP 103). Metres, seconds, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.sim.geometry import corridor_bounds, wrap_angle


@dataclass(frozen=True)
class ExpertConfig:
    """How the expert steers (the law: `line_following_rate`)."""

    lookahead: tuple[float, ...] = (1.2, 2.0, 3.0, 4.0, 5.5)
    """Stations ahead where the free space is measured, m; their middles, weighted by 1/d², are
    the line the expert holds (`line_target`)."""
    heading_gain: float = 2.2
    """Heading error → yaw rate, 1/s (k_ψ)."""
    lookahead_time: float = 1.55
    """Time to the point on the line the nose aims at, s (T; the lookahead is v·T). With
    ``heading_gain`` it sets the damping: ζ = ½·√(k_ψ·T) (0.92), and ω = √(k_ψ/T) (1.19 rad/s)."""
    min_speed: float = 0.3
    """Speed below which the lookahead stays at ``min_speed``·T, m/s (a hover has no course)."""
    max_intercept: float = math.radians(45.0)
    """Largest angle between the nose and the line when far off it, rad."""
    max_yaw_rate: float = math.radians(45.0)
    """Yaw rate at command ±1, rad/s."""
    smoothing: float = 0.0
    """Time constant of the stick low-pass, s; 0: none (the law is smooth in the state, and a
    lag in the loop costs damping: 0.05 s added 0.8° of heading overshoot)."""
    margin: float = 0.4
    """Clearance kept from obstacle edges, beyond the drone's hull, m."""

    def __post_init__(self) -> None:
        if not self.lookahead or min(self.lookahead) <= 0:
            raise OrchardNavError(f"lookahead must be positive distances, got {self.lookahead}")
        for name in ("heading_gain", "lookahead_time", "min_speed", "max_yaw_rate"):
            if getattr(self, name) <= 0:
                raise OrchardNavError(f"ExpertConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.max_intercept <= math.pi / 2:
            raise OrchardNavError(f"ExpertConfig.max_intercept must be in (0, π/2] rad, "
                                  f"got {self.max_intercept}")
        for name in ("smoothing", "margin"):
            if getattr(self, name) < 0:
                raise OrchardNavError(f"ExpertConfig.{name} must be ≥ 0, got {getattr(self, name)}")


def free_space_targets(
    circles: np.ndarray, x: float, lane_y: float, half_width: float, cfg: ExpertConfig, hull_radius: float
) -> np.ndarray:
    """(K, 2) aim points [x, y]: the middle of the free corridor at each lookahead station, m."""
    points = []
    for d in cfg.lookahead:
        right, left = corridor_bounds(circles, x + d, lane_y, half_width, hull_radius + cfg.margin)
        points.append((x + d, 0.5 * (left + right)))
    return np.array(points)


def line_target(targets: np.ndarray, x: float) -> float:
    """The line to hold, y in m: the middles of the free space ahead, ``targets`` (K, 2) from
    `free_space_targets`, weighted by 1/d² (d: how far ahead of ``x``, m) so that the nearest
    narrowing counts most, as an aim through each point would."""
    d = targets[:, 0] - x
    w = 1.0 / d**2
    return float(np.sum(w * targets[:, 1]) / np.sum(w))


def line_following_rate(offset: float, heading_error: float, speed: float, cfg: ExpertConfig) -> float:
    """The line-following law: yaw rate, rad/s (positive turns left).

    ψ_d = −atan(e / (max(v, v_min)·T)), limited to ± ``max_intercept``, and r = k_ψ·(ψ_d − ψ).
    Linearised (ė = v·ψ): ë + k_ψ·ė + (k_ψ/T)·e = 0, a second-order response with
    ω = √(k_ψ/T) and ζ = ½·√(k_ψ·T) whatever the speed.

    Args:
        offset: e, the drone's y minus the line's, m (positive: left of it).
        heading_error: ψ, the nose's yaw relative to the line's direction, rad (positive: left).
        speed: v, forward speed over ground, m/s.
        cfg: the gains.
    """
    lookahead = max(speed, cfg.min_speed) * cfg.lookahead_time
    intercept = -math.atan(offset / lookahead)
    intercept = max(-cfg.max_intercept, min(cfg.max_intercept, intercept))
    return cfg.heading_gain * wrap_angle(intercept - heading_error)


def expert_yaw_rate(
    pos: np.ndarray,
    vel_world: np.ndarray,
    yaw: float,
    circles: np.ndarray,
    lane_y: float,
    half_width: float,
    cfg: ExpertConfig,
    hull_radius: float,
) -> float:
    """Desired yaw rate, rad/s (positive turns left), before smoothing.

    Args:
        pos: (3,) lane frame, m.  vel_world: (3,) lane frame, m/s.  yaw: rad, 0 along the lane.
        circles: (M, 4) obstacle circles at the drone's height (``ObstacleField.near``).
        lane_y: centre line of the flown lane, y, m.  half_width: half the row spacing, m.
        cfg: the gains.  hull_radius: the drone's, m.
    """
    targets = free_space_targets(circles, float(pos[0]), lane_y, half_width, cfg, hull_radius)
    offset = float(pos[1]) - line_target(targets, float(pos[0]))
    speed = math.hypot(float(vel_world[0]), float(vel_world[1]))
    return line_following_rate(offset, wrap_angle(yaw), speed, cfg)


class Expert:
    """The expert with its stick smoothing (state: the last command).

    Args:
        cfg: steering settings.
        ctrl_dt: control period, s.
    """

    def __init__(self, cfg: ExpertConfig | None = None, ctrl_dt: float = 1.0 / 30.0) -> None:
        self.cfg = cfg or ExpertConfig()
        self.ctrl_dt = ctrl_dt
        self.command = 0.0

    def reset(self) -> None:
        """Sticks centred."""
        self.command = 0.0

    def act(
        self,
        pos: np.ndarray,
        vel_world: np.ndarray,
        yaw: float,
        circles: np.ndarray,
        lane_y: float,
        half_width: float,
        hull_radius: float,
    ) -> float:
        """Smoothed command in [-1, 1] for this tick (arguments as `expert_yaw_rate`'s)."""
        cfg = self.cfg
        rate = expert_yaw_rate(pos, vel_world, yaw, circles, lane_y, half_width, cfg, hull_radius)
        target = max(-1.0, min(1.0, rate / cfg.max_yaw_rate))
        alpha = 1.0 if cfg.smoothing == 0 else 1.0 - math.exp(-self.ctrl_dt / cfg.smoothing)
        self.command += alpha * (target - self.command)
        return self.command
