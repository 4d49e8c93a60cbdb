"""The simulated expert: steers like a skilled pilot who sees the true state and the trees.

Pure functions of explicit inputs (the privileged geometry), so it is testable without MuJoCo.
It aims through the middle of the free space a few metres ahead (around protruding branches,
back to the lane centre), corrects for sideways drift, and moves its sticks smoothly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orchardnav.sim.geometry import corridor_bounds, wrap_angle


@dataclass(frozen=True)
class ExpertConfig:
    """How the expert steers."""

    lookahead: tuple[float, ...] = (1.2, 2.0, 3.0, 4.0, 5.5)
    """Stations ahead where the free space is measured, m."""
    heading_gain: float = 1.2
    """Heading error → yaw rate, 1/s. Higher gains track no better and make the sticks weave
    (``docs/dagger.md``, the simulated pilot)."""
    max_yaw_rate: float = math.radians(45.0)
    """Yaw rate at command ±1, rad/s."""
    smoothing: float = 0.12
    """Time constant of the stick low-pass, s."""
    margin: float = 0.4
    """Clearance kept from obstacle edges, beyond the drone's hull, m."""
    crab_time_constant: float = 0.0
    """Low-pass on the crab angle (velocity course minus heading), s; 0: this tick's crab. The
    heading must lead the course by a side drift's steady crab, not by a turn's transient one
    (the velocity follows the nose with a lag of ≈ 1 s); a 2 s low-pass held perturbed flights
    better but lost unperturbed ones, so it is off by default (``docs/dagger.md``)."""

    def __post_init__(self) -> None:
        if not self.lookahead or min(self.lookahead) <= 0:
            raise ValueError(f"lookahead must be positive distances, got {self.lookahead}")
        if (self.heading_gain <= 0 or self.max_yaw_rate <= 0 or self.smoothing < 0 or self.margin < 0
                or self.crab_time_constant < 0):
            raise ValueError(f"invalid ExpertConfig {self}")


def free_space_targets(
    circles: np.ndarray, x: float, lane_y: float, half_width: float, cfg: ExpertConfig, hull_radius: float
) -> np.ndarray:
    """(K, 2) aim points [x, y]: the middle of the free corridor at each lookahead station, m."""
    points = []
    for d in cfg.lookahead:
        right, left = corridor_bounds(circles, x + d, lane_y, half_width, hull_radius + cfg.margin)
        points.append((x + d, 0.5 * (left + right)))
    return np.array(points)


def crab_angle(vel_world: np.ndarray, yaw: float) -> float:
    """Velocity course minus heading, rad (0 below 0.2 m/s). vel_world: (3,) m/s; yaw: rad."""
    speed = math.hypot(float(vel_world[0]), float(vel_world[1]))
    return wrap_angle(math.atan2(float(vel_world[1]), float(vel_world[0])) - yaw) if speed > 0.2 else 0.0


def expert_yaw_rate(
    pos: np.ndarray,
    vel_world: np.ndarray,
    yaw: float,
    circles: np.ndarray,
    lane_y: float,
    half_width: float,
    cfg: ExpertConfig,
    hull_radius: float,
    crab: float | None = None,
) -> float:
    """Desired yaw rate, rad/s (positive turns left), before smoothing.

    Args:
        pos: (3,) world ENU, m.  vel_world: (3,) m/s.  yaw: rad.
        circles: (M, 4) obstacle circles at the drone's height (``ObstacleField.near``).
        lane_y: centre line of the flown lane, world y, m.  half_width: half the row spacing, m.
        crab: the crab angle the heading leads the course by, rad; None: this tick's
            (`crab_angle`).
    """
    targets = free_space_targets(circles, float(pos[0]), lane_y, half_width, cfg, hull_radius)
    dx = targets[:, 0] - pos[0]
    dy = targets[:, 1] - pos[1]
    weights = 1.0 / dx
    course_des = float(np.sum(weights * np.arctan2(dy, dx)) / np.sum(weights))
    # Fly the course, not the nose: under a side drift the heading must lead the course.
    if crab is None:
        crab = crab_angle(vel_world, yaw)
    heading_des = course_des - crab
    return cfg.heading_gain * wrap_angle(heading_des - yaw)


class Expert:
    """The expert with its stick smoothing (state: the last command and the low-passed crab).

    Args:
        cfg: steering settings.
        ctrl_dt: control period, s.
    """

    def __init__(self, cfg: ExpertConfig | None = None, ctrl_dt: float = 1.0 / 30.0) -> None:
        self.cfg = cfg or ExpertConfig()
        self.ctrl_dt = ctrl_dt
        self.command = 0.0
        self.crab = 0.0

    def reset(self) -> None:
        """Sticks centred, no drift known."""
        self.command = 0.0
        self.crab = 0.0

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
        """Smoothed command in [-1, 1] for this tick."""
        crab = crab_angle(vel_world, yaw)
        if self.cfg.crab_time_constant > 0:
            self.crab += (1.0 - math.exp(-self.ctrl_dt / self.cfg.crab_time_constant)) * (crab - self.crab)
            crab = self.crab
        rate = expert_yaw_rate(pos, vel_world, yaw, circles, lane_y, half_width, self.cfg, hull_radius, crab)
        target = max(-1.0, min(1.0, rate / self.cfg.max_yaw_rate))
        alpha = 1.0 if self.cfg.smoothing == 0 else 1.0 - math.exp(-self.ctrl_dt / self.cfg.smoothing)
        self.command += alpha * (target - self.command)
        return self.command
