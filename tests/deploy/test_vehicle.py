"""A plain pymavlink client against an in-process `SimVehicle`, ticked on a synthetic clock."""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from orchardnav.deploy.autopilot import AUTOPILOTS, PX4_SETPOINT_MASK, px4_mode_name
from orchardnav.deploy.link import mav, mavutil
from orchardnav.deploy.vehicle import SimVehicle
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

DT = 1.0 / 30.0
"""The vehicle's control tick (`SimConfig`'s 30 Hz), s: one step of the synthetic clock."""
TICKS_PER_S = 30
VEHICLE = (1, 1)
"""(system, component) of the vehicle."""
VELOCITY_MASK = PX4_SETPOINT_MASK
"""z, vx, vy and yaw rate used; x, y, vz, accelerations and yaw ignored."""
FORCE_DISARM = 21196.0
"""``MAV_CMD_COMPONENT_ARM_DISARM`` param2 that disarms in the air."""
NAN = float("nan")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _int32_as_float(value: int) -> float:
    """PX4's bytewise parameter encoding: an INT32's bytes in ``param_value``."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def _float_as_int32(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def _mode(heartbeat: Any) -> str:
    return px4_mode_name(heartbeat.custom_mode)


def _armed(heartbeat: Any) -> bool:
    return bool(heartbeat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def _horizontal_speed(pos: Any) -> float:
    return math.hypot(pos.vx, pos.vy)


class Rig:
    """A `SimVehicle` and a pymavlink client (245/190), the vehicle ticked on a synthetic clock.

    Received messages come back as (tick time, message): the time (s) of the tick after which the
    client read them (over loopback a message is there as soon as it is sent).
    """

    def __init__(self, vehicle: SimVehicle, client: Any) -> None:
        self.vehicle, self.client = vehicle, client
        self.ticks = 0
        self.last: dict[str, Any] = {}
        """The newest message of each type."""

    @property
    def now(self) -> float:
        """Time of the next tick, s (a tick count times `DT`: no drift)."""
        return self.ticks * DT

    def run(self, n: int, before_each: Callable[[], None] | None = None) -> list[tuple[float, Any]]:
        """Tick ``n`` times, calling ``before_each`` (e.g. a setpoint) before each tick; returns
        what the client received."""
        got = []
        for _ in range(n):
            if before_each is not None:
                before_each()
            t = self.now
            self.vehicle.tick(t)
            self.ticks += 1
            got += [(t, msg) for msg in self._drain()]
        return got

    def run_s(self, seconds: float, before_each: Callable[[], None] | None = None) -> list[tuple[float, Any]]:
        return self.run(round(seconds * TICKS_PER_S), before_each)

    def _drain(self) -> list[Any]:
        select.select([self.client.port], [], [], 0.005)
        out = []
        while (msg := self.client.recv_match(blocking=False)) is not None:
            if msg.get_type() != "BAD_DATA":
                self.last[msg.get_type()] = msg
                out.append(msg)
        return out

    def _delivered(self) -> None:
        """Wait (a few ms at most) until what the client sent is at the vehicle's socket, so that
        the next tick reads it."""
        select.select([self.vehicle.link.conn.port], [], [], 0.1)

    def command(self, command: int, *params: float) -> int:
        """``COMMAND_LONG`` with unused params NaN (as MAVSDK sends), one tick; the ``COMMAND_ACK``
        result."""
        p = [float(v) for v in params] + [NAN] * (7 - len(params))
        self.client.mav.command_long_send(*VEHICLE, command, 0, *p)
        self._delivered()
        acks = [m for _, m in self.run(1) if m.get_type() == "COMMAND_ACK" and m.command == command]
        deadline = time.monotonic() + 0.2  # in case loopback was slow: still this tick's answer
        while not acks and time.monotonic() < deadline:
            acks = [m for m in self._drain() if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert len(acks) == 1, f"command {command}: {len(acks)} COMMAND_ACKs"
        assert (acks[0].target_system, acks[0].target_component) == (245, 190)
        return int(acks[0].result)

    def set_mode(self, mode: str) -> int:
        """``MAV_CMD_DO_SET_MODE`` to a PX4 mode; the result."""
        return self.command(mav.MAV_CMD_DO_SET_MODE, *AUTOPILOTS["px4"].set_mode_params(mode))

    def setpoint(self, frame: int = mav.MAV_FRAME_LOCAL_NED, mask: int = VELOCITY_MASK, *, x: float = 0.0,
                 y: float = 0.0, z: float | None = None, vx: float = 0.0, vy: float = 0.0,
                 yaw_rate: float = 0.0) -> None:
        """One ``SET_POSITION_TARGET_LOCAL_NED`` (m, m/s, rad/s; NED); ``z`` None: the current z."""
        z = self.last["LOCAL_POSITION_NED"].z if z is None else z
        self.client.mav.set_position_target_local_ned_send(0, *VEHICLE, frame, mask, x, y, z, vx, vy, 0.0,
                                                           0.0, 0.0, 0.0, 0.0, yaw_rate)
        self._delivered()

    def heartbeat_every_tick(self) -> None:
        """``MAV_CMD_SET_MESSAGE_INTERVAL``: a HEARTBEAT each tick, so the mode shows at once."""
        assert self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 1e6 * DT) == mav.MAV_RESULT_ACCEPTED

    def take_off_in_offboard(self, height: float = 1.8) -> None:
        """Arm on the ground, one setpoint at ``height`` m and OFFBOARD (MAVSDK's
        ``offboard.start()``), then that setpoint until the vehicle is there: flying."""
        assert self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        self.setpoint(z=-height)
        assert self.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED
        self.run_s(4.0, lambda: self.setpoint(z=-height))
        assert abs(self.last["LOCAL_POSITION_NED"].z + height) < 0.15, "did not climb"


def named(got: list[tuple[float, Any]], name: str) -> list[Any]:
    """The messages ``name`` among what `Rig.run` returned, in order."""
    return [m for _, m in got if m.get_type() == name]


def timed(got: list[tuple[float, Any]], name: str) -> list[tuple[float, Any]]:
    return [(t, m) for t, m in got if m.get_type() == name]


@pytest.fixture
def port() -> int:
    return _free_udp_port()


@pytest.fixture
def client(port: int) -> Iterator[Any]:
    """The client: listens, and answers whoever spoke (the vehicle)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
    yield conn
    conn.close()


@pytest.fixture
def lines() -> list[str]:
    """The vehicle's status lines."""
    return []


@pytest.fixture
def vehicle(client: Any, port: int, lines: list[str]) -> Iterator[SimVehicle]:
    v = SimVehicle(f"udpout:127.0.0.1:{port}", FlightConditions(row_length=10.0, speed=1.0),
                   SimConfig(image_width=32, image_height=32), pilot=None, seed=0, log=lines.append)
    yield v
    v.close()


@pytest.fixture
def rig(vehicle: SimVehicle, client: Any) -> Rig:
    r = Rig(vehicle, client)
    r.run(1)  # the first telemetry: the client (udpin) now knows where to answer
    return r


# -- telemetry ---------------------------------------------------------------------------------


def test_vehicle_announces_a_disarmed_px4_quadrotor_and_streams_its_telemetry(rig: Rig) -> None:
    got = rig.run_s(1.0)
    heartbeats = named(got, "HEARTBEAT")
    assert heartbeats, "no HEARTBEAT in 1 s"
    hb = heartbeats[-1]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == VEHICLE
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4
    assert hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert _mode(hb) == rig.vehicle.state.mode
    assert not _armed(hb)
    received = {m.get_type() for _, m in got} | set(rig.last)
    for name in ("SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED", "ALTITUDE",
                 "RC_CHANNELS", "GLOBAL_POSITION_INT"):
        assert name in received, f"no {name} in 1 s"
    assert rig.last["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_ON_GROUND
    height = -rig.last["LOCAL_POSITION_NED"].z
    assert rig.last["ALTITUDE"].altitude_relative == pytest.approx(height, abs=1e-3)


# -- commands ----------------------------------------------------------------------------------


def test_arm_is_acknowledged_and_shows_in_the_heartbeat(rig: Rig) -> None:
    assert rig.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    heartbeats = named(rig.run_s(1.0), "HEARTBEAT")
    assert heartbeats and all(_armed(hb) for hb in heartbeats)


def test_unknown_command_is_unsupported(rig: Rig) -> None:
    assert rig.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED


def test_request_message_148_sends_autopilot_version(rig: Rig) -> None:
    # `Rig.command` sends params 2–7 as NaN, as MAVSDK does.
    assert rig.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) \
        == mav.MAV_RESULT_ACCEPTED
    version = rig.last["AUTOPILOT_VERSION"]
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_message_interval_minus_one_stops_a_stream_and_zero_restores_its_default_rate(rig: Rig) -> None:
    # MAVLink: "Set to -1 to disable and 0 to request default rate" (MAV_CMD_SET_MESSAGE_INTERVAL).
    attitude = mav.MAVLINK_MSG_ID_ATTITUDE
    assert rig.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, -1) == mav.MAV_RESULT_ACCEPTED
    assert not named(rig.run_s(0.5), "ATTITUDE")
    assert rig.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 0) == mav.MAV_RESULT_ACCEPTED
    assert len(named(rig.run_s(1.0), "ATTITUDE")) >= TICKS_PER_S - 1


def test_autopilot_version_advertises_the_bytewise_parameter_encoding_it_uses(rig: Rig) -> None:
    # MAVLink: one of PARAM_ENCODE_BYTEWISE / PARAM_ENCODE_C_CAST must be set if parameters are served.
    assert rig.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) \
        == mav.MAV_RESULT_ACCEPTED
    caps = rig.last["AUTOPILOT_VERSION"].capabilities
    assert caps & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not caps & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST


def test_altitude_amsl_agrees_with_global_position_int(rig: Rig) -> None:
    # Both from the same tick: GLOBAL_POSITION_INT.alt is HOME's 16 m AMSL plus the height.
    assert rig.last["ALTITUDE"].altitude_amsl == pytest.approx(rig.last["GLOBAL_POSITION_INT"].alt / 1e3,
                                                               abs=0.01)


# -- offboard ----------------------------------------------------------------------------------


def test_offboard_is_refused_until_a_setpoint_arrives(rig: Rig) -> None:
    """PX4: a mode whose requirements fail now is TEMPORARILY_REJECTED (OFFBOARD: no setpoint
    within COM_OF_LOSS_T), with a STATUSTEXT."""
    assert rig.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert rig.set_mode("OFFBOARD") == mav.MAV_RESULT_TEMPORARILY_REJECTED
    rig.setpoint(z=-1.8)
    assert rig.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED
    heartbeats = named(rig.run_s(1.0, lambda: rig.setpoint(z=-1.8)), "HEARTBEAT")
    assert heartbeats and _mode(heartbeats[-1]) == "OFFBOARD"
    assert rig.last["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_IN_AIR


def test_offboard_falls_back_to_posctl_after_com_of_loss_t_and_holds(rig: Rig) -> None:
    rig.heartbeat_every_tick()
    rig.take_off_in_offboard()
    rig.run_s(1.0, lambda: rig.setpoint(vy=1.0))  # flying east
    last_setpoint_t = rig.now - DT
    assert _horizontal_speed(rig.last["LOCAL_POSITION_NED"]) > 0.5, "not flying when offboard is lost"
    got = rig.run_s(1.5)
    loss_t = rig.vehicle.params["COM_OF_LOSS_T"]
    # A HEARTBEAT each tick, so the mode is known at every age of the last setpoint; only the tick
    # at exactly COM_OF_LOSS_T is left out (the clock's rounding decides it).
    modes = [(t - last_setpoint_t, _mode(hb)) for t, hb in timed(got, "HEARTBEAT")]
    assert {m for age, m in modes if age < loss_t - DT / 2} == {"OFFBOARD"}
    assert {m for age, m in modes if age > loss_t + DT / 2} == {"POSCTL"}
    texts = [m.text for m in named(got, "STATUSTEXT")]
    assert any("Offboard lost" in text and "POSCTL" in text for text in texts), texts
    lost_at = next(t for t, hb in timed(got, "HEARTBEAT") if _mode(hb) == "POSCTL")
    held = [(t, p) for t, p in timed(got + rig.run_s(3.0), "LOCAL_POSITION_NED") if t >= lost_at]
    slow = [t - lost_at for t, p in held if _horizontal_speed(p) < 0.15]
    assert slow and slow[0] <= 3.0, f"still moving 3 s after the fallback: {slow[:1]}"
    x0, y0 = held[0][1].x, held[0][1].y
    assert max(math.hypot(p.x - x0, p.y - y0) for _, p in held) < 0.6, "flew off instead of holding"


def test_com_obl_rc_act_5_set_bytewise_makes_the_fallback_auto_loiter(rig: Rig) -> None:
    rig.client.mav.param_set_send(*VEHICLE, b"COM_OBL_RC_ACT", _int32_as_float(5), mav.MAV_PARAM_TYPE_INT32)
    rig._delivered()
    echoes = [p for p in named(rig.run(1), "PARAM_VALUE") if p.param_id == "COM_OBL_RC_ACT"]
    assert len(echoes) == 1
    assert echoes[0].param_type == mav.MAV_PARAM_TYPE_INT32
    assert _float_as_int32(echoes[0].param_value) == 5
    rig.heartbeat_every_tick()
    rig.take_off_in_offboard()
    got = rig.run_s(1.5)
    assert _mode(named(got, "HEARTBEAT")[-1]) == "AUTO.LOITER"


def test_param_request_list_lists_the_offboard_parameters(rig: Rig) -> None:
    rig.client.mav.param_request_list_send(*VEHICLE)
    rig._delivered()
    params = {p.param_id: p for p in named(rig.run(1), "PARAM_VALUE")}
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_OVERRIDE"} <= set(params)
    assert params["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert params["COM_OF_LOSS_T"].param_type == mav.MAV_PARAM_TYPE_REAL32
    assert _float_as_int32(params["COM_OBL_RC_ACT"].param_value) == 0
    assert all(p.param_count == len(params) for p in params.values())


# -- frames ------------------------------------------------------------------------------------


def test_vehicle_starts_heading_east_along_the_row(rig: Rig) -> None:
    assert rig.last["ATTITUDE"].yaw == pytest.approx(math.pi / 2, abs=0.15)  # NED: clockwise from north
    assert rig.last["GLOBAL_POSITION_INT"].hdg / 100.0 == pytest.approx(90.0, abs=math.degrees(0.15))


def _fly(rig: Rig, seconds: float, **setpoint: Any) -> tuple[Any, Any]:
    """Take off in OFFBOARD and stream one setpoint for ``seconds``; LOCAL_POSITION_NED before and
    after."""
    rig.take_off_in_offboard()
    start = rig.last["LOCAL_POSITION_NED"]
    setpoint.setdefault("z", start.z)
    rig.run_s(seconds, lambda: rig.setpoint(**setpoint))
    assert rig.vehicle.state.mode == "OFFBOARD" and not rig.vehicle.state.crashed
    return start, rig.last["LOCAL_POSITION_NED"]


def test_local_ned_velocity_east_moves_local_position_y(rig: Rig) -> None:
    start, end = _fly(rig, 2.0, vy=1.0)
    assert end.y - start.y > 1.0
    assert abs(end.x - start.x) < 0.3
    assert end.vy > 0.5


def test_local_ned_velocity_north_moves_local_position_x(rig: Rig) -> None:
    start, end = _fly(rig, 1.5, vx=1.0)
    assert end.x - start.x > 0.5
    assert abs(end.y - start.y) < 0.3


def test_body_ned_velocity_forward_moves_east_along_the_heading(rig: Rig) -> None:
    start, end = _fly(rig, 2.0, frame=mav.MAV_FRAME_BODY_NED, vx=1.0)
    assert end.y - start.y > 1.0
    assert abs(end.x - start.x) < 0.3


def test_positive_ned_yaw_rate_turns_clockwise(rig: Rig) -> None:
    yaw0 = rig.last["ATTITUDE"].yaw
    _fly(rig, 1.5, yaw_rate=0.3)
    att = rig.last["ATTITUDE"]
    assert att.yawspeed == pytest.approx(0.3, abs=0.05)
    assert att.yaw - yaw0 > 0.2


def test_z_setpoint_brings_the_vehicle_to_that_height(rig: Rig) -> None:
    _, end = _fly(rig, 4.0, z=-1.5)
    assert end.z == pytest.approx(-1.5, abs=0.1)
    assert rig.last["ALTITUDE"].altitude_relative == pytest.approx(1.5, abs=0.1)


# -- disarm and land ---------------------------------------------------------------------------


def test_disarm_in_the_air_is_denied_unless_forced(rig: Rig) -> None:
    rig.take_off_in_offboard()
    rig.run(3, rig.setpoint)
    assert rig.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_DENIED
    assert rig.vehicle.state.armed
    assert rig.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM) == mav.MAV_RESULT_ACCEPTED
    heartbeats = named(rig.run_s(1.0), "HEARTBEAT")
    assert heartbeats and not _armed(heartbeats[-1])


def test_nav_land_lands_and_disarms(rig: Rig) -> None:
    rig.heartbeat_every_tick()
    rig.take_off_in_offboard()
    rig.run(3, rig.setpoint)
    assert rig.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    got = rig.run_s(1.0)
    hb = named(got, "HEARTBEAT")[-1]
    assert _mode(hb) == "AUTO.LAND"
    assert not _armed(hb)
    assert named(got, "EXTENDED_SYS_STATE")[-1].landed_state == mav.MAV_LANDED_STATE_ON_GROUND


# -- faults ------------------------------------------------------------------------------------


def test_stopped_heartbeat_leaves_the_other_telemetry_flowing(rig: Rig) -> None:
    rig.vehicle.faults.heartbeat_stopped = True
    got = rig.run_s(2.0)
    counts = {name: len(named(got, name)) for name in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED",
                                                       "SYS_STATUS")}
    assert counts["HEARTBEAT"] == 0
    assert counts["ATTITUDE"] >= 50 and counts["LOCAL_POSITION_NED"] >= 50 and counts["SYS_STATUS"] >= 1
    rig.vehicle.faults.heartbeat_stopped = False
    assert named(rig.run_s(1.0), "HEARTBEAT")


# -- PX4's rules (orchardnav.deploy.px4_rules) -------------------------------------------------


def _set_param(rig: Rig, name: str, value: int) -> None:
    rig.client.mav.param_set_send(*VEHICLE, name.encode(), _int32_as_float(value), mav.MAV_PARAM_TYPE_INT32)
    rig._delivered()
    rig.run(1)
    assert rig.vehicle.params[name] == value


def test_the_vehicle_starts_disarmed_on_the_ground_and_stays_there(rig: Rig) -> None:
    rig.run_s(1.0)
    assert rig.last["LOCAL_POSITION_NED"].z > -0.2 and not _armed(rig.last["HEARTBEAT"])
    assert rig.last["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_ON_GROUND
    assert rig.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    rig.run_s(1.0)  # armed in AUTO.LOITER on the ground: it holds there
    assert rig.last["LOCAL_POSITION_NED"].z > -0.2 and not rig.vehicle.state.crashed


@pytest.mark.parametrize(("param7", "height"), [(16.0 + 1.5, 1.5), (NAN, 1.8)])
def test_takeoff_climbs_to_param7_amsl_or_mis_takeoff_alt_then_loiters(rig: Rig, param7: float,
                                                                       height: float) -> None:
    """PX4: MAV_CMD_NAV_TAKEOFF param7 is altitude AMSL (home 16 m here), NaN MIS_TAKEOFF_ALT (set
    to the flight's height); AUTO.TAKEOFF ends in AUTO.LOITER at that altitude."""
    rig.heartbeat_every_tick()
    assert rig.command(mav.MAV_CMD_NAV_TAKEOFF) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # disarmed
    assert rig.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    result = rig.command(mav.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, param7)
    assert result == mav.MAV_RESULT_ACCEPTED
    modes = [_mode(hb) for hb in named(rig.run_s(5.0), "HEARTBEAT")]
    assert modes[0] == "AUTO.TAKEOFF" and modes[-1] == "AUTO.LOITER"
    assert rig.last["LOCAL_POSITION_NED"].z == pytest.approx(-height, abs=0.15)
    assert rig.last["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_IN_AIR


def test_offboard_is_granted_while_disarmed_as_px4_allows_any_mode_change(rig: Rig) -> None:
    rig.setpoint()
    assert rig.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED
    assert not rig.vehicle.state.armed


def test_without_a_valid_local_position_offboard_and_arming_are_temporarily_rejected(rig: Rig) -> None:
    """PX4: the setpoint carries z, so offboard needs a valid local position estimate; the mode
    change is answered TEMPORARILY_REJECTED with the reason in a STATUSTEXT."""
    rig.vehicle.faults.position_invalid = True
    assert rig.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    rig.setpoint()
    assert rig.set_mode("OFFBOARD") == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert "no local position" in rig.last["STATUSTEXT"].text
    rig.vehicle.faults.position_invalid = False
    rig.setpoint()
    assert rig.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED


def test_do_set_mode_without_the_custom_mode_flag_is_refused(rig: Rig) -> None:
    """PX4 reads param2/param3 as its modes only with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1."""
    rig.setpoint()
    assert rig.command(mav.MAV_CMD_DO_SET_MODE, 0, 6, 0) == mav.MAV_RESULT_DENIED
    assert rig.vehicle.state.mode == "AUTO.LOITER"


@pytest.mark.parametrize(("action", "mode", "armed"), [
    (0, "POSCTL", True), (1, "ALTCTL", True), (2, "MANUAL", True), (3, "AUTO.RTL", True),
    (4, "AUTO.LAND", False), (5, "AUTO.LOITER", True), (6, "AUTO.LOITER", False), (7, "AUTO.LOITER", False),
])
def test_every_com_obl_rc_act_value_is_its_own_action(rig: Rig, action: int, mode: str, armed: bool) -> None:
    """PX4's COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold,
    6 Terminate, 7 Disarm (the last two stop the motors: in the air, a crash). While the fallback
    holds, HEARTBEAT.system_status is CRITICAL."""
    _set_param(rig, "COM_OBL_RC_ACT", action)
    rig.heartbeat_every_tick()
    rig.take_off_in_offboard()
    got = rig.run_s(1.5)
    hb = named(got, "HEARTBEAT")[-1]
    assert (_mode(hb), _armed(hb)) == (mode, armed)
    assert rig.vehicle.state.crashed is (action in (6, 7))
    if armed:
        assert hb.system_status == mav.MAV_STATE_CRITICAL


def test_after_offboard_loss_px4_returns_to_offboard_on_setpoints_unless_the_pilot_chose(rig: Rig) -> None:
    """PX4 ≥ 1.14: the user's intended mode stays OFFBOARD through the fallback (CURRENT_MODE) and the
    fallback clears with its cause; a mode the pilot selects meanwhile becomes the intended one."""
    from orchardnav.deploy.autopilot import px4_custom_mode

    rig.heartbeat_every_tick()
    rig.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 436, 1e6 * DT)
    rig.take_off_in_offboard()
    rig.run_s(1.5)
    cur = rig.last["CURRENT_MODE"]
    assert cur.custom_mode == px4_custom_mode("POSCTL")
    assert cur.intended_custom_mode == px4_custom_mode("OFFBOARD")
    got = rig.run_s(0.5, rig.setpoint)
    assert _mode(named(got, "HEARTBEAT")[-1]) == "OFFBOARD"
    assert named(got, "HEARTBEAT")[-1].system_status != mav.MAV_STATE_CRITICAL
    rig.run_s(1.5)  # lost again; this time the pilot chooses POSCTL while it holds
    assert rig.set_mode("POSCTL") == mav.MAV_RESULT_ACCEPTED
    got = rig.run_s(1.0, rig.setpoint)
    assert {_mode(hb) for hb in named(got, "HEARTBEAT")} == {"POSCTL"}
    assert rig.last["CURRENT_MODE"].intended_custom_mode == px4_custom_mode("POSCTL")


@pytest.mark.parametrize(("override", "mode", "taken"), [
    (1, "AUTO.LOITER", True), (1, "OFFBOARD", False), (3, "OFFBOARD", True), (0, "AUTO.LOITER", False),
])
def test_com_rc_override_the_sticks_take_over_auto_modes_and_offboard_as_its_bits_say(
        rig: Rig, override: int, mode: str, taken: bool) -> None:
    """PX4's COM_RC_OVERRIDE (default 1): bit 0 the auto modes, bit 1 offboard; a stick moved past
    COM_RC_STICK_OV (30 %) switches to POSCTL."""
    _set_param(rig, "COM_RC_OVERRIDE", override)
    rig.take_off_in_offboard()
    if mode == "AUTO.LOITER":
        assert rig.set_mode("AUTO.LOITER") == mav.MAV_RESULT_ACCEPTED
    rig.vehicle.move_sticks(0.2, 0.0)  # within COM_RC_STICK_OV: nothing
    rig.run(2, rig.setpoint)
    assert rig.vehicle.state.mode == mode
    rig.vehicle.move_sticks(0.5, 0.0)
    rig.run(2, rig.setpoint)
    assert rig.vehicle.state.mode == ("POSCTL" if taken else mode)
