"""The `Controller` protocol: what flies the drone, in simulation and on a real one."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """Observation → normalised yaw-rate command.

    ``obs`` holds ``keys.OBS_IMAGE`` (uint8 (H, W, 3) RGB, any size) and ``keys.OBS_STATE``
    (float32 (6,), ``keys.STATE_NAMES``). The command is in [-1, 1]; +1 turns left at the
    maximum yaw rate.
    """

    def reset(self) -> None:
        """Forget any memory of the previous flight (previous frame, filters)."""

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """The command for this tick, in [-1, 1]."""


class ConstantController:
    """Always the same command; ``ConstantController(0.0)`` is the fly-straight reference."""

    def __init__(self, command: float = 0.0) -> None:
        if not -1.0 <= command <= 1.0:
            raise ValueError(f"command must be in [-1, 1], got {command}")
        self.command = float(command)

    def reset(self) -> None:
        """Nothing to forget."""

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """The constant command."""
        return self.command
