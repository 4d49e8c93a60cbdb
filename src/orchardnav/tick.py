"""One control tick as it is flown and recorded: the typed record every stage passes on.

Shared control (``pilot``) produces ticks, the recorder (``data``) writes them, importers build
them from real flight logs. It lives at the package root because the pilot, which makes ticks,
sits below the data layer, which stores them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class EncodedFrame(NamedTuple):
    """A camera frame kept as its encoded bytes (importers store source JPEG/PNG files as-is)."""

    data: bytes
    """The encoded image; it must decode to RGB8 (height, width, 3)."""
    height: int
    """Frame height, px."""
    width: int
    """Frame width, px."""
    codec: str
    """``jpeg``, ``png`` or ``raw`` (``data.schema.CODECS``)."""


class Tick(NamedTuple):
    """One control tick.

    Attributes:
        timestamp: time of the camera frame, s (any epoch; non-decreasing within a flight).
        image: camera frame, uint8 (H, W, 3) RGB, or an `EncodedFrame`.
        state: policy state (6,) float32 as ``keys.STATE_NAMES`` (rad, m/s, rad/s, m).
        command: the command that flew, normalised yaw rate in [-1, 1] (+ turns left).
        controlled_by: ``keys.AGENT`` or ``keys.PILOT``: who flew this tick.
        pilot_command: the pilot's own command when known (also while the agent flies, and
            unperturbed on a perturbed demonstration), else NaN.
        iteration: imitation iteration; None: the episode's.
    """

    timestamp: float
    image: np.ndarray | EncodedFrame
    state: np.ndarray
    command: float
    controlled_by: str
    pilot_command: float = math.nan
    iteration: int | None = None
