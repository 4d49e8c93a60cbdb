"""Disturbances: seeded wind gusts, a constant airframe imbalance, noise on the policy state.

All draws come from the generator handed in, so a flight is reproducible from its seed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DisturbanceConfig:
    """Disturbance levels; ``DisturbanceConfig.off()`` switches everything off."""

    gust_std: float = 0.6
    """Standard deviation of the horizontal wind, m/s."""
    gust_time_constant: float = 2.5
    """Correlation time of the gusts (Ornstein–Uhlenbeck), s."""
    drag_coeff: float = 0.35
    """Linear aerodynamic drag on the air-relative velocity, N/(m/s)."""
    imbalance_force: float = 0.25
    """Magnitude of the constant sideways force in the body frame (its sign drawn per flight), N."""
    state_noise_std: tuple[float, float, float, float, float, float] = (0.01, 0.01, 0.03, 0.03, 0.02, 0.02)
    """Noise on the policy state [roll, pitch, vx, vy, yaw_rate, height] (rad, m/s, rad/s, m)."""
    windy_gust_scale: float = 2.5
    """In ``windy`` weather the gusts' standard deviation is this many times ``gust_std``."""

    def __post_init__(self) -> None:
        for name in ("gust_std", "drag_coeff", "imbalance_force", "windy_gust_scale"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if self.gust_time_constant <= 0:
            raise ValueError(f"gust_time_constant must be > 0, got {self.gust_time_constant}")
        if len(self.state_noise_std) != 6 or min(self.state_noise_std) < 0:
            raise ValueError(f"state_noise_std must be 6 values ≥ 0, got {self.state_noise_std}")

    def for_weather(self, weather: str) -> DisturbanceConfig:
        """The levels in ``weather``: gusts ``windy_gust_scale`` times stronger when windy."""
        if weather != "windy":
            return self
        return dataclasses.replace(self, gust_std=self.gust_std * self.windy_gust_scale)

    @classmethod
    def off(cls) -> DisturbanceConfig:
        """Still air, a balanced airframe and exact state."""
        return cls(gust_std=0.0, imbalance_force=0.0, state_noise_std=(0.0,) * 6)


class Disturbances:
    """The disturbance processes of one flight.

    Args:
        cfg: levels.
        rng: the flight's generator.
    """

    def __init__(self, cfg: DisturbanceConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.wind = np.zeros(2)
        """Horizontal wind, world ENU, m/s."""
        sign = 1.0 if rng.random() < 0.5 else -1.0
        self.imbalance_body_y = sign * cfg.imbalance_force * rng.uniform(0.6, 1.0)
        """Constant sideways force along body y (FLU), N."""
        if cfg.gust_std > 0:
            self.wind = rng.normal(0.0, cfg.gust_std, 2)

    def advance(self, dt: float) -> None:
        """Advance the gusts by ``dt`` seconds (exact OU discretisation)."""
        if self.cfg.gust_std == 0:
            return
        a = math.exp(-dt / self.cfg.gust_time_constant)
        self.wind = a * self.wind + self.cfg.gust_std * math.sqrt(1 - a * a) * self.rng.normal(0.0, 1.0, 2)

    def force_world(self, vel_world: np.ndarray, yaw: float) -> np.ndarray:
        """(3,) disturbance force on the airframe, world ENU, N: drag in the wind + imbalance."""
        rel = self.wind - vel_world[:2]
        f = np.zeros(3)
        f[:2] = self.cfg.drag_coeff * rel
        f[0] += -math.sin(yaw) * self.imbalance_body_y
        f[1] += math.cos(yaw) * self.imbalance_body_y
        f[2] = -self.cfg.drag_coeff * vel_world[2]
        return f

    def noisy_state(self, state: np.ndarray) -> np.ndarray:
        """The policy state with measurement noise added (a copy)."""
        std = np.asarray(self.cfg.state_noise_std)
        if not std.any():
            return state.copy()
        return (state + self.rng.normal(0.0, 1.0, state.shape) * std).astype(state.dtype)
