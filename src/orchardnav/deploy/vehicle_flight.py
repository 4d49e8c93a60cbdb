"""The simulated vehicle's flight laws: the setpoints (yaw rate, rad/s + left; forward and left,
m/s in the heading frame; height, m) each PX4 mode flies, from the vehicle's state
(`orchardnav.deploy.vehicle.SimVehicle`, passed as ``v``) and the simulator's true state."""

from __future__ import annotations

import math
from typing import Any

from orchardnav.deploy import frames as F
from orchardnav.deploy.link import mav

HOLD_GAIN = 1.0
"""Position-hold gain, (m/s)/m; the hold's speed is capped at 1 m/s."""
YAW_GAIN = 2.0
"""Yaw-hold gain, (rad/s)/rad."""
_YAW_IGNORE = 1 << 10
_YAW_RATE_IGNORE = 1 << 11


def hold(v: Any) -> tuple[float, float, float, float]:
    """Setpoints (yaw rate, forward, left, height) that hold position."""
    s, d = v.state, v.sim.drone_state()
    hx, hy = s.hold_xy or (float(d.pos[0]), float(d.pos[1]))
    ex, ey = hx - float(d.pos[0]), hy - float(d.pos[1])
    k = HOLD_GAIN * min(1.0, 1.0 / max(1e-9, HOLD_GAIN * math.hypot(ex, ey)))
    yaw = float(d.rpy[2])
    c, sn = math.cos(yaw), math.sin(yaw)
    return 0.0, k * (c * ex + sn * ey), k * (-sn * ex + c * ey), s.hold_height

def offboard(v: Any) -> tuple[float, float, float, float]:
    """Setpoints of the last ``SET_POSITION_TARGET_LOCAL_NED`` (its type mask)."""
    sp, s, d = v.state.setpoint, v.state, v.sim.drone_state()
    yaw = float(d.rpy[2])
    mask = int(sp.type_mask)
    body = sp.coordinate_frame != mav.MAV_FRAME_LOCAL_NED
    if not body and not mask & 0b100:  # PX4 drops positions in the body frames
        s.hold_height = -float(sp.z)
    elif not mask & 0b100000:
        s.hold_height -= float(sp.vz) * v.cfg.ctrl_dt
    _, fwd, left, height = hold(v)
    if not mask & 0b11000:
        if body:
            fwd, left = float(sp.vx), -float(sp.vy)
        else:
            fwd, left = F.velocity_heading_frame((float(sp.vx), float(sp.vy)), yaw)
        s.hold_xy = (float(d.pos[0]), float(d.pos[1]))
    elif not body and not mask & 0b11:
        e, n = float(sp.y), float(sp.x)
        s.hold_xy = (e, n)
        _, fwd, left, height = hold(v)
    if not mask & _YAW_RATE_IGNORE:
        yaw_rate = -float(sp.yaw_rate)
    elif not mask & _YAW_IGNORE:
        yaw_rate = YAW_GAIN * F.wrap_angle(F.yaw_ned(float(sp.yaw)) - yaw)
    else:
        yaw_rate = 0.0
    return yaw_rate, fwd, left, s.hold_height

def sticks(v: Any) -> tuple[float, float, float, float]:
    s = v.state
    if abs(s.pitch_stick) < 0.05 and abs(s.yaw_stick) < 0.05:
        return hold(v)
    d = v.sim.drone_state()
    s.hold_xy = (float(d.pos[0]), float(d.pos[1]))
    return (math.radians(v.params["MPC_MAN_Y_MAX"]) * s.yaw_stick,
            v.params["MPC_VEL_MANUAL"] * s.pitch_stick, 0.0, s.hold_height)

def go_home(v: Any) -> tuple[float, float, float, float]:
    """AUTO.RTL: climb to ``RTL_RETURN_ALT``, fly over home, then land."""
    s, d = v.state, v.sim.drone_state()
    s.hold_height = max(s.hold_height, v.params["RTL_RETURN_ALT"])
    if float(d.pos[2]) >= s.hold_height - 0.5:
        s.hold_xy = v._home_xy
    setpoints = hold(v)
    if s.hold_xy == v._home_xy and math.hypot(float(d.pos[0]) - v._home_xy[0],
                                                 float(d.pos[1]) - v._home_xy[1]) < 0.5:
        v._enter("AUTO.LAND")
    return setpoints
