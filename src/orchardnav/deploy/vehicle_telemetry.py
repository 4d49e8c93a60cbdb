"""What the simulated vehicle (`orchardnav.deploy.vehicle`) sends: each telemetry message as
PX4 fills it, from the vehicle's state and the simulator's true state (frames converted in
`orchardnav.deploy.frames`)."""

from __future__ import annotations

import math
import struct
import time
from typing import Any

import numpy as np

from orchardnav.deploy import frames as F
from orchardnav.deploy.autopilot import px4_custom_mode
from orchardnav.deploy.link import mav
from orchardnav.deploy.px4_rules import PARAMS

STREAMS = {"ATTITUDE": 30, "LOCAL_POSITION_NED": 32, "ALTITUDE": 141, "RC_CHANNELS": 65,
           "GLOBAL_POSITION_INT": 33, "SYS_STATUS": 1, "EXTENDED_SYS_STATE": 245, "HEARTBEAT": 0,
           "HOME_POSITION": 242, "CURRENT_MODE": 436}
"""Message ids of what the vehicle sends."""
HOME = (38.5382, -121.7617, 16.0)
"""Latitude, longitude (°) and altitude (m AMSL) of the local origin: an orchard at Davis, CA."""
RC_SWITCH_CHANNEL = 7
"""The pilot's "AI mode" switch: above 1500 µs the agent may fly (the authors' channel 7)."""


def send_message(vehicle: Any, msg_id: int) -> bool:
    """Send ``msg_id`` from ``vehicle`` (a `SimVehicle`) now; False: not a message it sends."""
    m, s, sim = vehicle.link.mav, vehicle.state, vehicle.sim
    boot_ms = int(1e3 * (time.monotonic() - vehicle._boot)) & 0xFFFFFFFF
    d = sim.drone_state()
    if msg_id == STREAMS["HEARTBEAT"]:
        if vehicle.faults.heartbeat_stopped:
            return True
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if s.armed else 0)
        if s.mode != "OFFBOARD":
            base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        status = mav.MAV_STATE_CRITICAL if s.failsafe else \
            mav.MAV_STATE_ACTIVE if s.in_air else mav.MAV_STATE_STANDBY
        m.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, px4_custom_mode(s.mode),
                         status)
    elif msg_id == STREAMS["ATTITUDE"]:
        roll, pitch, yaw = F.attitude_frd(*(float(v) for v in d.rpy))
        p, q, r = F.rates_frd(*(float(v) for v in d.rate_body))
        m.attitude_send(boot_ms, roll, pitch, yaw, p, q, r)
    elif msg_id == STREAMS["LOCAL_POSITION_NED"]:
        (x, y, z), (vx, vy, vz) = F.ENU_NED @ d.pos, F.ENU_NED @ d.vel_world
        m.local_position_ned_send(boot_ms, x, y, z, vx, vy, vz)
    elif msg_id == STREAMS["ALTITUDE"]:
        h = float(d.pos[2])
        m.altitude_send(int(1e3 * boot_ms), HOME[2] + h, HOME[2] + h, h, h, h, h)
    elif msg_id == STREAMS["RC_CHANNELS"]:
        if vehicle.faults.rc_lost:
            return True
        ch = [1500] * 18
        ch[1] = int(1500 + 500 * s.pitch_stick)
        ch[2] = 1500
        ch[3] = int(1500 - 500 * s.yaw_stick)
        ch[RC_SWITCH_CHANNEL - 1] = 1000 if s.pilot_flying else 2000
        m.rc_channels_send(boot_ms, 8, *ch, 255)
    elif msg_id == STREAMS["SYS_STATUS"]:
        sensors = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
                   | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_PREARM_CHECK)
        healthy = sensors & ~mav.MAV_SYS_STATUS_PREARM_CHECK if s.crashed else sensors
        m.sys_status_send(sensors, sensors, healthy, 200, 16000, 1000, 90, 0, 0, 0, 0, 0, 0)
    elif msg_id == STREAMS["GLOBAL_POSITION_INT"]:
        lat, lon, alt = geodetic(F.ENU_NED @ d.pos)
        (vn, ve, vd) = F.ENU_NED @ d.vel_world
        m.global_position_int_send(boot_ms, lat, lon, alt, int(1e3 * float(d.pos[2])), int(100 * vn),
                                   int(100 * ve), int(100 * vd), int(100 * math.degrees(
                                       F.yaw_ned(float(d.rpy[2])) % (2 * math.pi))))
    elif msg_id == STREAMS["CURRENT_MODE"]:
        m.current_mode_send(0, px4_custom_mode(s.mode), px4_custom_mode(s.intended_mode))
    elif msg_id == STREAMS["EXTENDED_SYS_STATE"]:
        landed = mav.MAV_LANDED_STATE_IN_AIR if s.in_air else mav.MAV_LANDED_STATE_ON_GROUND
        m.extended_sys_state_send(mav.MAV_VTOL_STATE_MC, landed)
    elif msg_id == STREAMS["HOME_POSITION"]:
        lat, lon, alt = geodetic(np.zeros(3))
        m.home_position_send(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
    elif msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
        m.autopilot_version_send(caps, (1 << 24) | (15 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                 0, 0, 1)
    else:
        return False
    return True


def geodetic(ned: np.ndarray) -> tuple[int, int, int]:
    """``GLOBAL_POSITION_INT``'s lat, lon (degE7) and altitude (mm AMSL) of a local NED position
    (m) from `HOME` (flat earth: rows are tens of metres)."""
    lat0, lon0, alt0 = HOME
    lat = lat0 + math.degrees(float(ned[0]) / 6_378_137.0)
    lon = lon0 + math.degrees(float(ned[1]) / (6_378_137.0 * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(1e3 * (alt0 - float(ned[2]))))


def handle_param(vehicle: Any, msg: Any) -> None:
    """The parameter protocol: list, read and set `px4_rules.PARAMS` (PX4's bytewise encoding of
    INT32 values in ``param_value``); each answered with ``PARAM_VALUE``."""
    name = msg.get_type()
    if name == "PARAM_REQUEST_LIST":
        for i, key in enumerate(PARAMS):
            _send_param(vehicle, key, i)
    elif name == "PARAM_REQUEST_READ":
        key = msg.param_id if msg.param_index < 0 else list(PARAMS)[msg.param_index] \
            if msg.param_index < len(PARAMS) else ""
        if key in PARAMS:
            _send_param(vehicle, key, list(PARAMS).index(key))
    elif name == "PARAM_SET" and msg.param_id in PARAMS:
        kind = PARAMS[msg.param_id][1]
        value = msg.param_value if kind == mav.MAV_PARAM_TYPE_REAL32 else \
            struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
        vehicle.params[msg.param_id] = value
        _send_param(vehicle, msg.param_id, list(PARAMS).index(msg.param_id))



def _send_param(vehicle: Any, key: str, index: int) -> None:
    value, kind = vehicle.params[key], PARAMS[key][1]
    wire = float(value) if kind == mav.MAV_PARAM_TYPE_REAL32 else \
        struct.unpack("<f", struct.pack("<i", int(value)))[0]
    vehicle.link.mav.param_value_send(key.encode(), wire, kind, len(PARAMS), index)
