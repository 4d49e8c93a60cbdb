"""MAVLink's frames and the project's, both ways: the one place they are converted.

MAVLink speaks NED for the world (x north, y east, z down; yaw clockwise from north) and FRD
for the body (x forward, y right, z down); ``ATTITUDE`` is ZYX Euler angles of FRD in NED, its
rates FRD. The project speaks ENU and FLU (REP 103; yaw anticlockwise from east, + turns left).

With ``T`` swapping x/y and negating z (ENU ↔ NED) and ``B = diag(1, -1, -1)`` (FLU ↔ FRD),
``R_ned_frd = T · R_enu_flu · B``, which in Euler angles is: roll the same, pitch negated, yaw
``π/2 − yaw``. Body rates: p the same, q and r negated. Heights are above the local origin
(PX4's home), so on flat ground the height is ``−z``.
"""

from __future__ import annotations

import math

import numpy as np

ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""ENU → NED (its own inverse)."""
FLU_FRD = np.diag([1.0, -1.0, -1.0])
"""FLU → FRD (its own inverse)."""


def wrap_angle(a: float) -> float:
    """``a`` (rad) in [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_ned(yaw_enu: float) -> float:
    """Heading in NED (rad, clockwise from north) of an ENU yaw (rad, anticlockwise from east);
    the map is its own inverse."""
    return wrap_angle(math.pi / 2.0 - yaw_enu)


def attitude_frd(roll: float, pitch: float, yaw_enu: float) -> tuple[float, float, float]:
    """``ATTITUDE`` roll, pitch, yaw (rad, FRD in NED) of the project's (rad, FLU in ENU); the
    map is its own inverse."""
    return roll, -pitch, yaw_ned(yaw_enu)


def rates_frd(p: float, q: float, r: float) -> tuple[float, float, float]:
    """Body rates FRD (rad/s) of body rates FLU, and back."""
    return p, -q, -r


def rotation_ned_frd(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) FRD → NED rotation of ``ATTITUDE``'s ZYX Euler angles (rad)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def policy_state(roll: float, pitch: float, yaw: float, yawspeed: float,
                 vel_ned: tuple[float, float, float], z_ned: float) -> np.ndarray:
    """The policy's state (6,) float32 (``keys.STATE_NAMES``: roll, pitch, body vx, body vy, yaw
    rate — FLU, rad, m/s, rad/s — and height, m) from ``ATTITUDE`` (rad, rad/s, FRD in NED) and
    ``LOCAL_POSITION_NED`` (m/s, m)."""
    v_frd = rotation_ned_frd(roll, pitch, yaw).T @ np.asarray(vel_ned, dtype=np.float64)
    return np.array([roll, -pitch, v_frd[0], -v_frd[1], -yawspeed, -z_ned], dtype=np.float32)


def velocity_heading_frame(vel_ned: tuple[float, float], yaw_enu: float) -> tuple[float, float]:
    """A horizontal NED velocity (m/s) as (forward, left) in the heading frame of ``yaw_enu``."""
    ve, vn = float(vel_ned[1]), float(vel_ned[0])
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    return c * ve + s * vn, -s * ve + c * vn
