"""Cascaded flight control as in the paper's system architecture (Sec. 3.3, Fig. 7).

height and forward-speed hold → velocity loop → attitude loop → angular-rate loop → mixer.
The yaw-rate command (from the policy or the pilot) goes straight to the rate loop. Pure
functions of explicit inputs: the same code is testable without MuJoCo.

Frames: world ENU; body FLU; the *heading* frame is the world frame rotated by the yaw alone.
Angles in rad, rates in rad/s. Quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orchardnav.sim import constants as C


@dataclass(frozen=True)
class ControlConfig:
    """Gains and limits of the cascaded controller."""

    kp_height: float = 1.5
    """Height error → climb rate, 1/s."""
    max_climb_rate: float = 1.0
    """m/s."""
    kp_vz: float = 4.0
    """Climb-rate error → vertical acceleration, 1/s."""
    ki_vz: float = 2.0
    """Integral gain of the vertical velocity loop, 1/s²."""
    kp_vx: float = 2.0
    """Forward-speed error → acceleration, 1/s."""
    ki_vx: float = 1.0
    """Integral gain of the forward-speed loop, 1/s²."""
    kp_vy: float = 5.0
    """Lateral-velocity error → acceleration, 1/s. The velocity follows the nose with a lag of
    ≈ 1/kp_vy: at 1 /s (≈ 0.85 s with the drag) a 30° heading step carried the drone 0.1 m
    further sideways and cost the pilot 3° more heading overshoot than at 5 /s (``docs/dagger.md``)."""
    ki_vy: float = 3.0
    """Integral gain of the lateral-velocity loop, 1/s²: a steady side force (the airframe's
    imbalance, a wind) leaves no drift (P only, 0: a hover drifted up to 0.15 m/s)."""
    max_tilt: float = math.radians(25.0)
    """Largest commanded roll or pitch, rad."""
    kp_attitude: float = 7.0
    """Attitude error → body rate, 1/s."""
    kp_rate: float = 22.0
    """Body-rate error → angular acceleration, 1/s."""
    kp_yaw_rate: float = 14.0
    """Yaw-rate error → angular acceleration, 1/s."""
    max_yaw_rate: float = math.radians(45.0)
    """Yaw rate at command ±1, rad/s."""

    def __post_init__(self) -> None:
        for name in ("kp_height", "kp_vz", "kp_vx", "kp_vy", "kp_attitude", "kp_rate", "kp_yaw_rate"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.ki_vy < 0:
            raise ValueError(f"ki_vy must be ≥ 0, got {self.ki_vy}")
        if not 0 < self.max_tilt < math.pi / 2:
            raise ValueError(f"max_tilt must be in (0, pi/2), got {self.max_tilt}")


def quat_to_euler(q: np.ndarray) -> tuple[float, float, float]:
    """(w, x, y, z) unit quaternion → ZYX Euler angles (roll, pitch, yaw), rad."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX Euler angles, rad → (4,) (w, x, y, z) quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def world_to_heading(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    """Rotate a horizontal world-ENU vector into the heading frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx + s * vy, -s * vx + c * vy


@dataclass
class ControllerMemory:
    """Integrator state of the cascaded controller (reset at the start of a flight)."""

    int_vx: float = 0.0
    """Integral of the forward-speed error, heading frame, m."""
    int_vz: float = 0.0
    """Integral of the climb-rate error, m."""
    int_vy: float = 0.0
    """Integral of the lateral-velocity error, heading frame, m."""


def allocation_matrix() -> np.ndarray:
    """(4, 4) map from rotor thrusts (N) to [total thrust N, τx, τy, τz N·m] (body FLU)."""
    a = np.zeros((4, 4))
    for i, (ang, spin) in enumerate(zip(C.ROTOR_ANGLES, C.ROTOR_SPIN, strict=True)):
        x, y = C.ARM_LENGTH * math.cos(ang), C.ARM_LENGTH * math.sin(ang)
        a[:, i] = (1.0, y, -x, spin * C.YAW_MOMENT_COEFF)
    return a


_MIXER = np.linalg.inv(allocation_matrix())


def mix(thrust: float, torque: tuple[float, float, float]) -> np.ndarray:
    """Total thrust (N) and body torque (N·m) → (4,) rotor thrusts, clipped to [0, max] N."""
    f = _MIXER @ np.array([thrust, torque[0], torque[1], torque[2]])
    return np.clip(f, 0.0, C.ROTOR_MAX_THRUST)


def cascaded_control(
    cfg: ControlConfig,
    mem: ControllerMemory,
    dt: float,
    height: float,
    vel_world: np.ndarray,
    rpy: tuple[float, float, float],
    rate_body: np.ndarray,
    height_ref: float,
    speed_ref: float,
    yaw_rate_cmd: float,
    lateral_ref: float = 0.0,
) -> np.ndarray:
    """One step of the whole cascade.

    Args:
        cfg: gains and limits.
        mem: integrators, updated in place.
        dt: time since the last call, s.
        height: height above the ground, m.
        vel_world: (3,) velocity in world ENU, m/s.
        rpy: (roll, pitch, yaw), rad.
        rate_body: (3,) angular velocity in body FLU, rad/s.
        height_ref: height to hold, m.  speed_ref: forward speed to hold, m/s.
        yaw_rate_cmd: commanded yaw rate, rad/s (clipped to ±``cfg.max_yaw_rate``).
        lateral_ref: sideways speed to hold, heading frame, m/s (+ left; 0 holds the track).

    Returns:
        (4,) rotor thrusts, N.
    """
    roll, pitch, yaw = rpy
    # Height and speed hold → desired acceleration in the heading frame.
    vz_ref = max(-cfg.max_climb_rate, min(cfg.max_climb_rate, cfg.kp_height * (height_ref - height)))
    ez = vz_ref - float(vel_world[2])
    mem.int_vz = max(-3.0, min(3.0, mem.int_vz + ez * dt))
    az = cfg.kp_vz * ez + cfg.ki_vz * mem.int_vz
    vx_h, vy_h = world_to_heading(float(vel_world[0]), float(vel_world[1]), yaw)
    ex = speed_ref - vx_h
    mem.int_vx = max(-2.0, min(2.0, mem.int_vx + ex * dt))
    ax = cfg.kp_vx * ex + cfg.ki_vx * mem.int_vx
    ey = lateral_ref - vy_h
    mem.int_vy = max(-2.0, min(2.0, mem.int_vy + ey * dt))
    ay = cfg.kp_vy * ey + cfg.ki_vy * mem.int_vy
    # Acceleration → attitude and collective thrust.
    g_az = max(0.3 * C.GRAVITY, C.GRAVITY + az)
    pitch_ref = max(-cfg.max_tilt, min(cfg.max_tilt, math.atan2(ax, g_az)))
    roll_ref = max(-cfg.max_tilt, min(cfg.max_tilt, math.atan2(-ay * math.cos(pitch_ref), g_az)))
    thrust = C.MASS * g_az / max(0.5, math.cos(roll) * math.cos(pitch))
    # Attitude → body rates; the yaw rate comes straight from the command.
    yaw_rate_ref = max(-cfg.max_yaw_rate, min(cfg.max_yaw_rate, yaw_rate_cmd))
    p_ref = cfg.kp_attitude * (roll_ref - roll)
    q_ref = cfg.kp_attitude * (pitch_ref - pitch)
    # Body rates → torques (inertia-scaled P).
    ixx, iyy, izz = C.INERTIA
    tau = (
        ixx * cfg.kp_rate * (p_ref - float(rate_body[0])),
        iyy * cfg.kp_rate * (q_ref - float(rate_body[1])),
        izz * cfg.kp_yaw_rate * (yaw_rate_ref - float(rate_body[2])),
    )
    return mix(thrust, tau)
