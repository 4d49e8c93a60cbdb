"""Names shared by every stage, written once: observation keys, the state vector, controllers."""

from __future__ import annotations

OBS_IMAGE = "image"
"""Observation key: camera frame, uint8 (H, W, 3) RGB."""
OBS_STATE = "state"
"""Observation key: policy state, float32 (6,) as ``STATE_NAMES``."""

STATE_NAMES: tuple[str, ...] = ("roll", "pitch", "body_vx", "body_vy", "yaw_rate", "height")
"""Policy state vector, in order: roll, pitch (rad), body-frame FLU velocity x, y (m/s),
yaw rate (rad/s, positive turns left), height above ground (m)."""
STATE_DIM = len(STATE_NAMES)

STATE_FLIP_SIGN: tuple[float, ...] = (-1.0, 1.0, 1.0, -1.0, -1.0, 1.0)
"""Multiplier that mirrors the state for a horizontal image flip (the command is negated)."""

AGENT = "agent"
"""``controlled_by`` value: the learned policy flew this tick."""
PILOT = "pilot"
"""``controlled_by`` value: the (simulated or human) pilot flew this tick."""

MAX_YAW_RATE_DEG = 45.0
"""Yaw rate at command ±1, deg/s (paper, Sec. 3.3: the limit that keeps visual odometry)."""

BUILTIN_PREFIX = "builtin:"
"""A controller named so is a built-in reference one (`orchardnav.models.builtin`), not a path:
stored and resolved as it is."""
