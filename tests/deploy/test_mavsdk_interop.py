"""MAVSDK against `orchardnav sim serve`: a client that is not ours must find a PX4 quadrotor in it.

MAVSDK-Python 4.x (the in-process C library, no mavsdk_server) listens on a free UDP port; the
simulator sends there, as PX4 SITL sends to 14540. Through MAVSDK alone the test sees telemetry
(finite position NED and attitude, a flight mode), arms, starts offboard with a velocity setpoint
(mode OFFBOARD), flies forward along its heading for ~2 s (the position moves that way), stops
offboard (mode leaves OFFBOARD: MAVSDK asks for AUTO.LOITER) and disarms, or lands where the
vehicle refuses to disarm in the air.

What MAVSDK 4.1 sends, for whoever changes the simulator: COMMAND_LONG only, to 1/1, from 245/190.
Unused command params are NaN. An unanswered command is sent 4 times 0.5 s apart and fails after
2 s; IN_PROGRESS waits up to 10 s. Offboard start is DO_SET_MODE(176) param1 = 1 | 128 when
armed, param2 = 6; stop and hold are param2 = 4, param3 = 3. Arm/disarm is 400 with param1 1/0.
Setpoints are SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, type mask 2503 (vx vy vz yaw), from
the first set_velocity_ned on at 20 Hz. Telemetry needs the vehicle's own streams: HEARTBEAT
(mode, armed), LOCAL_POSITION_NED (position NED), ATTITUDE (euler; ATTITUDE_QUATERNION alone is
not enough).
"""

from __future__ import annotations

import asyncio
import enum
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("mavsdk.asyncio", reason="needs MAVSDK-Python >= 4 (the native binding)")

from mavsdk import LogLevel, MavsdkError, log_subscribe, log_unsubscribe  # noqa: E402
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

BUDGET_S = 38.0
"""The whole test, start-up included."""
SERVE_TIMEOUT_S = 20.0
"""From the process's start to its `serving` line (imports and the world on a loaded machine)."""
DISCOVER_TIMEOUT_S = 8.0
"""From `serving` to MAVSDK's first HEARTBEAT of an autopilot."""
CALL_TIMEOUT_S = 6.0
"""One MAVSDK call; MAVSDK itself gives up on an unanswered command after 2 s."""
STATE_TIMEOUT_S = 5.0
"""A state to show in telemetry: a mode or armed state reaches MAVSDK with the next 1 Hz HEARTBEAT."""
SPEED = 1.0
"""Commanded forward speed, m/s."""
FLY_S = 2.0
MIN_ADVANCE_M = 0.5
"""Forward travel required after FLY_S at SPEED (2 m at that speed without any lag)."""


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve_command(port: int) -> list[str]:
    return [sys.executable, "-m", "orchardnav.cli.main", "sim", "serve",
            "--mavlink", f"udpout:127.0.0.1:{port}", "--row-length", "8", "--speed", "1.0",
            "--pilot", "none"]


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


async def _call(what: str, coro, timeout: float = CALL_TIMEOUT_S):
    """Await one MAVSDK call; a refusal or no answer fails the test naming the call."""
    try:
        return await asyncio.wait_for(coro, timeout)
    except TimeoutError:
        pytest.fail(f"{what}: no result in {timeout:.0f} s")
    except MavsdkError as exc:
        pytest.fail(f"{what} failed: {exc}")


async def _until(what: str, getter, ok, timeout: float = STATE_TIMEOUT_S):
    """Poll a telemetry getter (MAVSDK's latest value) until `ok(value)`; return that value."""
    deadline = time.monotonic() + timeout
    value = None
    while True:
        value = await _call(what, getter())
        if ok(value):
            return value
        if time.monotonic() > deadline:
            shown = value.name if isinstance(value, enum.Enum) else value  # an IntEnum's str is its int
            pytest.fail(f"{what}: not seen in {timeout:.0f} s; last value {shown}")
        await asyncio.sleep(0.1)


async def _wait_serving(proc: subprocess.Popen, log_path: Path) -> None:
    deadline = time.monotonic() + SERVE_TIMEOUT_S
    while not any(line.startswith("serving") for line in log_path.read_text(errors="replace").splitlines()):
        if proc.poll() is not None:
            pytest.fail(f"`sim serve` exited with code {proc.returncode} before its `serving` line")
        if time.monotonic() > deadline:
            pytest.fail(f"`sim serve` printed no `serving` line in {SERVE_TIMEOUT_S:.0f} s")
        await asyncio.sleep(0.1)


async def _fly(port: int, log_path: Path, status: dict) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as drone:
        # Listen before the simulator starts sending, so that no HEARTBEAT is lost to a closed port.
        await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(_serve_command(port), stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, cwd=log_path.parent,
                                    env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            await _wait_serving(proc, log_path)
            system = await drone.first_autopilot(timeout_s=DISCOVER_TIMEOUT_S)
            assert system is not None, \
                f"no autopilot HEARTBEAT on udp port {port} in {DISCOVER_TIMEOUT_S:.0f} s"
            assert await system.autopilot_type() == Autopilot.PX4
            assert await system.vehicle_type() == Vehicle.MULTICOPTER
            await _flight(system)
            assert proc.poll() is None, f"`sim serve` exited with code {proc.returncode} during the flight"
        finally:
            status["exit"] = proc.poll()
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


async def _flight(system) -> None:
    telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

    async def flight_mode() -> FlightMode:  # MAVSDK gives a bare int
        return FlightMode(await telemetry.flight_mode())

    # Telemetry: MAVSDK's defaults are NaN positions and angles and FlightMode.UNKNOWN, so a finite
    # value is one that came from the vehicle.
    await _until("position NED", telemetry.position_velocity_ned,
                 lambda pv: _finite(pv.position.north_m, pv.position.east_m, pv.position.down_m))
    await _until("attitude", telemetry.attitude_euler,
                 lambda e: _finite(e.roll_deg, e.pitch_deg, e.yaw_deg))
    mode = await _until("flight mode", flight_mode, lambda m: m != FlightMode.UNKNOWN)
    assert mode != FlightMode.OFFBOARD, "the vehicle is in OFFBOARD before anyone asked"

    await _call("arm", action.arm())
    await _until("armed", telemetry.armed, bool)

    # Forward = along the current heading, held (yaw in the setpoint is absolute, degrees from north).
    yaw_deg = (await _call("attitude", telemetry.attitude_euler())).yaw_deg
    north, east = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    await _call("velocity setpoint", offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, yaw_deg)))
    await _call("offboard start", offboard.start())
    await _until("flight mode OFFBOARD", flight_mode, lambda m: m == FlightMode.OFFBOARD)

    start = (await _call("position NED", telemetry.position_velocity_ned())).position
    forward = VelocityNedYaw(SPEED * north, SPEED * east, 0.0, yaw_deg)
    end_t = time.monotonic() + FLY_S
    while time.monotonic() < end_t:  # MAVSDK resends the last setpoint at 20 Hz in between
        await _call("velocity setpoint", offboard.set_velocity_ned(forward))
        await asyncio.sleep(0.1)
    end = (await _call("position NED", telemetry.position_velocity_ned())).position
    assert await _call("flight mode", flight_mode()) == FlightMode.OFFBOARD, \
        "the vehicle left OFFBOARD while setpoints were streaming"
    dn, de = end.north_m - start.north_m, end.east_m - start.east_m
    advance, sideways = dn * north + de * east, -dn * east + de * north
    assert advance > MIN_ADVANCE_M and advance > abs(sideways), (
        f"{FLY_S:.0f} s at {SPEED} m/s toward yaw {yaw_deg:.1f}° moved {advance:.2f} m forward and "
        f"{sideways:.2f} m sideways (NED {start} -> {end})")

    await _call("offboard stop", offboard.stop())
    await _until("flight mode other than OFFBOARD", flight_mode, lambda m: m != FlightMode.OFFBOARD)

    try:
        await asyncio.wait_for(action.disarm(), CALL_TIMEOUT_S)
    except ActionError as exc:  # a PX4 in the air refuses to disarm: land instead
        if exc.result == ActionResult.TIMEOUT:
            pytest.fail(f"disarm failed: {exc}")
        await _call("land", action.land())

        async def landing() -> tuple[FlightMode, bool]:
            return await flight_mode(), await telemetry.armed()

        await _until("landing (mode LAND, or disarmed once down)", landing,
                     lambda mode_armed: mode_armed[0] == FlightMode.LAND or not mode_armed[1])
    except TimeoutError:
        pytest.fail(f"disarm: no result in {CALL_TIMEOUT_S:.0f} s")
    else:
        await _until("disarmed", telemetry.armed, lambda armed: not armed)


def test_mavsdk_flies_the_served_simulator_in_offboard(tmp_path):
    port = _free_udp_port()
    log_path = tmp_path / "serve.log"
    mavsdk_log: list[str] = []
    status: dict = {}  # the server's exit code at teardown: None while it still ran

    def keep(level: LogLevel, message: str, file: str | None, line: int) -> bool:
        mavsdk_log.append(f"[{level.name}] {message}")
        return True  # not printed: shown below on failure

    log_subscribe(keep)
    try:
        asyncio.run(asyncio.wait_for(_fly(port, log_path, status), BUDGET_S))
    except BaseException as exc:
        served = log_path.read_text(errors="replace") if log_path.exists() else "(no log)"
        ended = ("not started" if "exit" not in status else "still running" if status["exit"] is None
                 else f"exit code {status['exit']}")
        print(f"--- sim serve (udp port {port}; at teardown: {ended}) ---\n{served[-6000:]}")
        print("--- MAVSDK ---\n" + "\n".join(mavsdk_log[-60:]))
        if isinstance(exc, TimeoutError):
            pytest.fail(f"MAVSDK interop did not finish in {BUDGET_S:.0f} s")
        raise
    finally:
        log_unsubscribe()
