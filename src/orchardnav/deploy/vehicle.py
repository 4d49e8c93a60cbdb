"""The simulator as a PX4 vehicle over MAVLink (``orchardnav sim serve``), paced in real time.

One MuJoCo flight down a row, flown by what a PX4 quadrotor would do with the messages it gets:

* **Telemetry** (system 1, component 1): ``HEARTBEAT`` at 1 Hz (PX4, quadrotor, ``custom_mode``
  with PX4's main and sub mode), ``SYS_STATUS`` and ``EXTENDED_SYS_STATE`` at 1 Hz, and each
  control tick ``ATTITUDE``, ``LOCAL_POSITION_NED``, ``ALTITUDE`` and ``RC_CHANNELS`` (rates
  changeable with ``MAV_CMD_SET_MESSAGE_INTERVAL``). ``AUTOPILOT_VERSION`` and ``HOME_POSITION``
  on request (``MAV_CMD_REQUEST_MESSAGE``), parameters through the parameter protocol.
* **Commands**, each answered with ``COMMAND_ACK``: arm/disarm, takeoff, land, set mode,
  message intervals and requests; others ``UNSUPPORTED``.
* **Offboard as PX4 applies it**: OFFBOARD is accepted only while setpoints arrive (the last
  within ``COM_OF_LOSS_T``, so one setpoint and then the mode switch, as MAVSDK's
  ``offboard.start()`` does, is enough); with none for ``COM_OF_LOSS_T`` it falls back to
  ``COM_OBL_RC_ACT`` (0 POSCTL, the default, or 5 AUTO.LOITER) and holds position.
  ``SET_POSITION_TARGET_LOCAL_NED`` in ``LOCAL_NED`` or ``BODY_NED``: position, velocity and
  yaw or yaw rate as the type mask says; z held where given.
* **The pilot.** The simulated pilot (`orchardnav.pilot`) watches the true state, as in every
  simulated flight. To take over it flips its switch: the mode goes to POSCTL, RC channel 7
  (the authors' "AI mode" switch) goes low, and it steers with the yaw stick (channel 4, 1500
  ± 500 µs = ∓45 °/s: right stick turns right) holding the pitch stick (channel 2) at the flight
  speed; to hand back it switches to OFFBOARD, which PX4 grants only while setpoints arrive.
  In POSCTL with centred sticks the vehicle holds position. Past the end of the row the pilot
  switches to AUTO.LAND; a collision is a crash (disarmed).
* **Camera**: each tick's frame to a `FrameServer` (``orchardnav://HOST:PORT``).

Simplified: the flight starts at the row's entrance at flight height and "takes off" at once
(on the ground it is frozen there, ``EXTENDED_SYS_STATE`` on ground); landing stops it.
"""

from __future__ import annotations

import math
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from orchardnav.deploy import frames as F
from orchardnav.deploy.autopilot import px4_custom_mode, px4_mode_name
from orchardnav.deploy.camera import FrameServer
from orchardnav.deploy.link import MavLink, mav
from orchardnav.pacing import Pacer
from orchardnav.pilot.shared_control import PilotConfig, SimulatedPilot
from orchardnav.sim.config import SimConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.world.conditions import FlightConditions

FLYING_MODES = ("OFFBOARD", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "AUTO.LOITER", "AUTO.TAKEOFF",
                "AUTO.LAND")
"""PX4 modes the vehicle flies (the stick modes all fly as POSCTL)."""
STICK_MODES = ("POSCTL", "ALTCTL", "MANUAL", "STABILIZED")
"""Modes in which the transmitter's sticks fly."""
PARAMS: dict[str, tuple[float, int]] = {
    "COM_OF_LOSS_T": (1.0, mav.MAV_PARAM_TYPE_REAL32),
    "COM_OBL_RC_ACT": (0, mav.MAV_PARAM_TYPE_INT32),
    "COM_RC_OVERRIDE": (0, mav.MAV_PARAM_TYPE_INT32),
    "MPC_MAN_Y_MAX": (45.0, mav.MAV_PARAM_TYPE_REAL32),
    "MPC_VEL_MANUAL": (2.0, mav.MAV_PARAM_TYPE_REAL32),
}
"""The PX4 parameters the vehicle honours, with PX4's defaults (``MPC_MAN_Y_MAX`` set to the
policy's ±45 °/s)."""
STREAMS = {"ATTITUDE": 30, "LOCAL_POSITION_NED": 32, "ALTITUDE": 141, "RC_CHANNELS": 65,
           "GLOBAL_POSITION_INT": 33, "SYS_STATUS": 1, "EXTENDED_SYS_STATE": 245, "HEARTBEAT": 0,
           "HOME_POSITION": 242}
"""Message ids of what the vehicle sends."""
HOME = (38.5382, -121.7617, 16.0)
"""Latitude, longitude (°) and altitude (m AMSL) of the local origin: an orchard at Davis, CA."""
RC_SWITCH_CHANNEL = 7
"""The pilot's "AI mode" switch: above 1500 µs the agent may fly (the authors' channel 7)."""
HOLD_GAIN = 1.0
"""Position-hold gain, (m/s)/m; the hold's speed is capped at 1 m/s."""
YAW_GAIN = 2.0
"""Yaw-hold gain, (rad/s)/rad."""

_POS_IGNORE = 0b111
_VEL_IGNORE = 0b111000
_YAW_IGNORE = 1 << 10
_YAW_RATE_IGNORE = 1 << 11


@dataclass
class Faults:
    """Faults to inject, as a pulled cable would: set them on a running vehicle."""

    camera_stalled: bool = False
    """No camera frames go out."""
    heartbeat_stopped: bool = False
    """No HEARTBEAT goes out (the link looks lost to the client)."""


@dataclass
class VehicleState:
    """What the vehicle knows of itself besides the physics."""

    mode: str = "AUTO.LOITER"
    armed: bool = False
    in_air: bool = False
    crashed: bool = False
    pilot_flying: bool = False
    setpoint: Any = None
    setpoint_time: float = -math.inf
    hold_xy: tuple[float, float] | None = None
    hold_height: float = 0.0
    yaw_stick: float = 0.0
    pitch_stick: float = 0.0
    takeovers: int = 0
    handbacks: int = 0


class SimVehicle:
    """A simulated PX4 quadrotor on one row, spoken to over MAVLink.

    Args:
        url: the vehicle's MAVLink address (`orchardnav.deploy.link`), e.g. ``udpout:127.0.0.1:14540``.
        conditions: the flight (preset, row, row length, season, light, weather, speed, height).
        sim_config: the simulator (camera size, rates).
        pilot: the simulated pilot's settings; None flies with no pilot watching.
        seed: seeds the flight (start offset, gusts) and the pilot.
        camera_out: ``orchardnav://HOST:PORT`` to serve the camera on, or None.
        in_air: start armed in the air in POSCTL, as after the pilot's take-off.
        log: where status lines go.
        block: a whole block is flown (``orchardnav fly --mission``): no landing past the row's
            end, and the pilot watches whichever lane the drone is in, either way, and not in
            the headland.
    """

    def __init__(self, url: str, conditions: FlightConditions, sim_config: SimConfig | None = None,
                 pilot: PilotConfig | None = None, seed: int = 0, camera_out: str | None = None,
                 in_air: bool = False, log: Callable[[str], None] = print, block: bool = False) -> None:
        self.cfg = sim_config or SimConfig()
        self.conditions = conditions
        self.log = log
        self.env = OrchardRowEnv(self.cfg, conditions=conditions)
        self.env.reset(seed=seed)
        self.sim = self.env.sim
        assert self.sim is not None
        self.block = block
        xs = [t.base[0] for t in self.sim.spec.trees] or [0.0, self.sim.spec.row_length]
        self._block_x = (min(xs), max(xs))
        self.sim.data.qvel[:] = 0.0  # hovering at the row's entrance
        self.pilot = SimulatedPilot(pilot, seed=seed, ctrl_dt=self.cfg.ctrl_dt) if pilot else None
        self.params = {k: v for k, (v, _) in PARAMS.items()}
        self.state = VehicleState()
        self.faults = Faults()
        self.setpoint_log: deque[tuple[float, float, float, float]] = deque(maxlen=100_000)
        """(arrival time on ``time.monotonic``, s; vx, vy, m/s; yaw rate, rad/s; NED) of the last
        setpoints received."""
        self.status_received: list[tuple[float, int, str]] = []
        """(time, s; severity; text) of every STATUSTEXT the onboard computer sent (the ground
        station's view of its warnings)."""
        self.state.hold_height = float(self.sim.data.qpos[2])
        self.intervals = {STREAMS[n]: self.cfg.ctrl_dt for n in ("ATTITUDE", "LOCAL_POSITION_NED",
                                                                  "ALTITUDE", "RC_CHANNELS")}
        self.intervals.update({STREAMS[n]: 1.0 for n in ("SYS_STATUS", "EXTENDED_SYS_STATE", "HEARTBEAT",
                                                          "HOME_POSITION")})
        self.intervals[STREAMS["GLOBAL_POSITION_INT"]] = 0.2
        self._default_intervals = dict(self.intervals)
        self._sent: dict[int, float] = {}
        self.link = MavLink(url, source_system=1, source_component=1)
        self.camera = FrameServer(camera_out) if camera_out else None
        self._boot = time.monotonic()
        if in_air:
            self.state.armed = self.state.in_air = True
            self._enter("POSCTL")

    # -- modes ---------------------------------------------------------------------------------

    def _enter(self, mode: str) -> None:
        s = self.state
        if mode == "AUTO.TAKEOFF":
            self.log("take-off (at once: the flight starts at flight height)")
            s.in_air, mode = True, "AUTO.LOITER"
        if mode != s.mode:
            self.log(f"mode {s.mode} → {mode}")
        s.mode = mode
        pos = self.sim.data.qpos
        s.hold_xy = (float(pos[0]), float(pos[1]))

    def offboard_alive(self, now: float) -> bool:
        """Setpoints arrive: the last came within ``COM_OF_LOSS_T``."""
        return now - self.state.setpoint_time <= self.params["COM_OF_LOSS_T"]

    def request_mode(self, mode: str, now: float) -> int:
        """Switch mode as PX4 would; returns a ``MAV_RESULT``."""
        if mode not in FLYING_MODES:
            return mav.MAV_RESULT_UNSUPPORTED
        if self.state.crashed:
            return mav.MAV_RESULT_DENIED
        if mode == "OFFBOARD" and not self.offboard_alive(now):
            self.status("Offboard denied: no setpoints", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED
        if mode in ("OFFBOARD", "AUTO.TAKEOFF") and self.state.armed:
            self.state.in_air = True
        self._enter(mode)
        return mav.MAV_RESULT_ACCEPTED

    # -- messages ------------------------------------------------------------------------------

    def status(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        """A ``STATUSTEXT`` to the client, and the log."""
        self.log(text)
        self.link.mav.statustext_send(severity, text.encode()[:50])

    def _handle(self, msg: Any, now: float) -> None:
        name = msg.get_type()
        if name == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.coordinate_frame in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED):  # PX4's two
                self.state.setpoint, self.state.setpoint_time = msg, now
                self.setpoint_log.append((now, float(msg.vx), float(msg.vy), float(msg.yaw_rate)))
        elif name in ("COMMAND_LONG", "COMMAND_INT"):
            raw = [msg.param1, msg.param2, msg.param3, msg.param4,
                   getattr(msg, "param5", getattr(msg, "x", 0)),
                   getattr(msg, "param6", getattr(msg, "y", 0)),
                   getattr(msg, "param7", getattr(msg, "z", 0))]
            params = [float(v) if math.isfinite(float(v)) else 0.0 for v in raw]  # unused: NaN
            result = self._command(int(msg.command), params, now)
            self.link.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                           msg.get_srcComponent())
        elif name == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
            self.status_received.append((now, int(msg.severity), text.rstrip("\x00")))
            self.log(f"ground station: {text}")
        elif name == "SET_MODE":
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            self.request_mode(px4_mode_name((main << 16) | (sub << 24)), now)
        elif name == "PARAM_REQUEST_LIST":
            for i, key in enumerate(PARAMS):
                self._send_param(key, i)
        elif name == "PARAM_REQUEST_READ":
            key = msg.param_id if msg.param_index < 0 else list(PARAMS)[msg.param_index] \
                if msg.param_index < len(PARAMS) else ""
            if key in PARAMS:
                self._send_param(key, list(PARAMS).index(key))
        elif name == "PARAM_SET" and msg.param_id in PARAMS:
            kind = PARAMS[msg.param_id][1]
            value = msg.param_value if kind == mav.MAV_PARAM_TYPE_REAL32 else \
                struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
            self.params[msg.param_id] = value
            self._send_param(msg.param_id, list(PARAMS).index(msg.param_id))

    def _send_param(self, key: str, index: int) -> None:
        value, kind = self.params[key], PARAMS[key][1]
        wire = float(value) if kind == mav.MAV_PARAM_TYPE_REAL32 else \
            struct.unpack("<f", struct.pack("<i", int(value)))[0]
        self.link.mav.param_value_send(key.encode(), wire, kind, len(PARAMS), index)

    def _command(self, cmd: int, p: list[float], now: float) -> int:
        s = self.state
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if s.crashed:
                    return mav.MAV_RESULT_DENIED
                s.armed = True
                self.log("armed")
                return mav.MAV_RESULT_ACCEPTED
            if s.in_air and int(p[1]) != 21196:
                return mav.MAV_RESULT_DENIED  # PX4 disarms in the air only when forced
            s.armed = s.in_air = False
            self.log("disarmed")
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            if not s.armed:
                return mav.MAV_RESULT_DENIED
            return self.request_mode("AUTO.TAKEOFF", now)
        if cmd == mav.MAV_CMD_NAV_LAND:
            return self.request_mode("AUTO.LAND", now)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            custom = (int(p[1]) << 16) | (int(p[2]) << 24)
            return self.request_mode(px4_mode_name(custom), now)
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, us = int(p[0]), p[1]
            if us < 0:
                self.intervals[msg_id] = math.inf
            elif us == 0:  # the default rate
                if msg_id in self._default_intervals:
                    self.intervals[msg_id] = self._default_intervals[msg_id]
                else:
                    self.intervals.pop(msg_id, None)
            else:
                self.intervals[msg_id] = us / 1e6
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return mav.MAV_RESULT_ACCEPTED if self._send_now(int(p[0])) else mav.MAV_RESULT_DENIED
        if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_now(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    # -- telemetry -----------------------------------------------------------------------------

    def _send_now(self, msg_id: int) -> bool:
        m, s, sim = self.link.mav, self.state, self.sim
        boot_ms = int(1e3 * (time.monotonic() - self._boot)) & 0xFFFFFFFF
        d = sim.drone_state()
        if msg_id == STREAMS["HEARTBEAT"]:
            if self.faults.heartbeat_stopped:
                return True
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if s.armed else 0)
            if s.mode != "OFFBOARD":
                base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            status = mav.MAV_STATE_ACTIVE if s.in_air else mav.MAV_STATE_STANDBY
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

    def _telemetry(self, now: float) -> None:
        for msg_id, interval in self.intervals.items():
            if now - self._sent.get(msg_id, -math.inf) >= interval - 1e-3:
                self._sent[msg_id] = now
                self._send_now(msg_id)

    # -- flight --------------------------------------------------------------------------------

    def _hold(self) -> tuple[float, float, float, float]:
        """Setpoints (yaw rate, forward, left, height) that hold position."""
        s, d = self.state, self.sim.drone_state()
        hx, hy = s.hold_xy or (float(d.pos[0]), float(d.pos[1]))
        ex, ey = hx - float(d.pos[0]), hy - float(d.pos[1])
        k = HOLD_GAIN * min(1.0, 1.0 / max(1e-9, HOLD_GAIN * math.hypot(ex, ey)))
        yaw = float(d.rpy[2])
        c, sn = math.cos(yaw), math.sin(yaw)
        return 0.0, k * (c * ex + sn * ey), k * (-sn * ex + c * ey), s.hold_height

    def _offboard(self) -> tuple[float, float, float, float]:
        """Setpoints of the last ``SET_POSITION_TARGET_LOCAL_NED`` (its type mask)."""
        sp, s, d = self.state.setpoint, self.state, self.sim.drone_state()
        yaw = float(d.rpy[2])
        mask = int(sp.type_mask)
        body = sp.coordinate_frame != mav.MAV_FRAME_LOCAL_NED
        if not body and not mask & 0b100:  # PX4 drops positions in the body frames
            s.hold_height = -float(sp.z)
        elif not mask & 0b100000:
            s.hold_height -= float(sp.vz) * self.cfg.ctrl_dt
        _, fwd, left, height = self._hold()
        if not mask & 0b11000:
            if body:
                fwd, left = float(sp.vx), -float(sp.vy)
            else:
                fwd, left = F.velocity_heading_frame((float(sp.vx), float(sp.vy)), yaw)
            s.hold_xy = (float(d.pos[0]), float(d.pos[1]))
        elif not body and not mask & 0b11:
            e, n = float(sp.y), float(sp.x)
            s.hold_xy = (e, n)
            _, fwd, left, height = self._hold()
        if not mask & _YAW_RATE_IGNORE:
            yaw_rate = -float(sp.yaw_rate)
        elif not mask & _YAW_IGNORE:
            yaw_rate = YAW_GAIN * F.wrap_angle(F.yaw_ned(float(sp.yaw)) - yaw)
        else:
            yaw_rate = 0.0
        return yaw_rate, fwd, left, s.hold_height

    def _sticks(self) -> tuple[float, float, float, float]:
        s = self.state
        if abs(s.pitch_stick) < 0.05 and abs(s.yaw_stick) < 0.05:
            return self._hold()
        d = self.sim.drone_state()
        s.hold_xy = (float(d.pos[0]), float(d.pos[1]))
        return (math.radians(self.params["MPC_MAN_Y_MAX"]) * s.yaw_stick,
                self.params["MPC_VEL_MANUAL"] * s.pitch_stick, 0.0, s.hold_height)

    def _pilot(self, now: float) -> None:
        """The simulated pilot: watch, take over by switch, steer, hand back by switch."""
        s, sim = self.state, self.sim
        in_lane = self._lane_of_block() if self.block else True
        if self.pilot is None or not s.in_air or not in_lane:  # the headland: the planner's turn
            return
        if s.mode == "OFFBOARD" or s.pilot_flying:
            wants = self.pilot.watch.update(sim.row_state(), self.conditions.speed)
            if wants and not s.pilot_flying:
                s.pilot_flying, s.takeovers = True, s.takeovers + 1
                self._enter("POSCTL")
            elif not wants and s.pilot_flying and \
                    self.request_mode("OFFBOARD", now) == mav.MAV_RESULT_ACCEPTED:
                s.pilot_flying, s.handbacks = False, s.handbacks + 1
        command = self.pilot.command(sim)  # every tick, as in simulated shared control
        if s.pilot_flying:
            s.yaw_stick = command
            s.pitch_stick = self.conditions.speed / self.params["MPC_VEL_MANUAL"]
        else:
            s.yaw_stick = s.pitch_stick = 0.0

    def _lane_of_block(self) -> bool:
        """In a block: put the pilot's watch on the lane the drone is in, the way it flies; False
        in the headland."""
        sim, d = self.sim, self.sim.drone_state()
        x, y = float(d.pos[0]), float(d.pos[1])
        if not self._block_x[0] - 0.5 <= x <= self._block_x[1] + 0.5:
            return False
        lane = min(max(int(math.floor(y / sim.spec.row_spacing)), 0), sim.spec.n_lanes - 1)
        direction = 1 if math.cos(float(d.rpy[2])) >= 0.0 else -1
        if (lane, direction) != (sim.lane, sim.direction):
            sim.enter_lane(lane, direction)
            if self.pilot is not None:
                self.pilot.reset()
            self.log(f"lane {lane}, flown {'+x' if direction == 1 else '-x'}")
        return True

    def tick(self, now: float) -> None:
        """One control tick: messages in, the pilot, the physics, telemetry and camera out."""
        for msg in self.link.poll():
            self._handle(msg, now)
        s, sim = self.state, self.sim
        self._pilot(now)
        if s.mode == "OFFBOARD" and not self.offboard_alive(now):
            fallback = "AUTO.LOITER" if int(self.params["COM_OBL_RC_ACT"]) == 5 else "POSCTL"
            self.status(f"Offboard lost: no setpoint for {self.params['COM_OF_LOSS_T']:g} s, {fallback}",
                        mav.MAV_SEVERITY_WARNING)
            self._enter(fallback)
        flown = s.mode in ("OFFBOARD", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED")
        if not self.block and s.in_air and flown and float(sim.data.qpos[0]) > sim.end_x:
            self.status("end of the row: landing")
            s.pilot_flying = False
            self._enter("AUTO.LAND")
        if s.in_air and s.mode != "AUTO.LAND":
            if s.mode == "OFFBOARD" and s.setpoint is not None:
                setpoints = self._offboard()
            elif s.mode in STICK_MODES:
                setpoints = self._sticks()
            else:
                setpoints = self._hold()
            sim.fly(*setpoints)
            if sim.collided:
                s.crashed, s.armed, s.in_air = True, False, False
                self.status("collision: crashed", mav.MAV_SEVERITY_CRITICAL)
        elif s.mode == "AUTO.LAND" and s.in_air:
            s.in_air = s.armed = False
            self.log("landed, disarmed")
        self._telemetry(now)
        if self.camera is not None and not self.faults.camera_stalled:
            self.camera.send(sim.render(), now)

    def serve(self, should_stop: Callable[[], bool] = lambda: False, max_time_s: float | None = None) -> None:
        """Tick in real time at the control rate until ``should_stop()`` or ``max_time_s``."""
        pacer = Pacer(self.cfg.ctrl_dt)
        start = pacer.due
        while not should_stop() and (max_time_s is None or pacer.due - start < max_time_s):
            self.tick(time.monotonic())
            pacer.tick()

    def close(self) -> None:
        """Close the link, the camera stream and the simulator."""
        self.link.close()
        if self.camera is not None:
            self.camera.close()
        self.env.close()

    def summary(self) -> dict[str, Any]:
        """Where the flight stands."""
        s, sim = self.state, self.sim
        return {"mode": s.mode, "armed": s.armed, "crashed": s.crashed, "takeovers": s.takeovers,
                "handbacks": s.handbacks, "x_m": float(sim.data.qpos[0]), "time_s": sim.time}


def geodetic(ned: np.ndarray) -> tuple[int, int, int]:
    """``GLOBAL_POSITION_INT``'s lat, lon (degE7) and altitude (mm AMSL) of a local NED position
    (m) from `HOME` (flat earth: rows are tens of metres)."""
    lat0, lon0, alt0 = HOME
    lat = lat0 + math.degrees(float(ned[0]) / 6_378_137.0)
    lon = lon0 + math.degrees(float(ned[1]) / (6_378_137.0 * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(1e3 * (alt0 - float(ned[2]))))
