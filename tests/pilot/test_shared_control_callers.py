"""The same seeded flight through every caller of the shared-control step (`pilot.step`): the
simulated loop (`shared_control.fly`), a row in the teleop window with the simulated pilot in the
person's place, a one-lane block mission, and the simulated PX4 vehicle over MAVLink (`SimVehicle`
ticked on a synthetic clock, a client sending the agent's setpoints). Their take-over records
agree: as many take-overs, the same rules, the same times and places.

The flight: a policy that always turns left at 0.4 × 45 °/s (`ConstantController`), watched by the
simulated pilot of seed 0, on row 2 of the mixed orchard, 12 m long, in calm air. Calm because the
vehicle reads no policy state while an env does, and the gusts draw from the same generator as the
policy state's noise: with gusts, the vehicle's air would differ from the env's.
"""

from __future__ import annotations

import math
import select
import socket
import time
from typing import Any

import numpy as np
import pytest

from orchardnav.controller import ConstantController
from orchardnav.mission.block import BlockConfig, fly_block
from orchardnav.mission.plan import PlanConfig
from orchardnav.pilot.shared_control import FlightLog, PilotConfig, SimulatedPilot, fly
from orchardnav.sim.config import SimConfig
from orchardnav.sim.disturbances import DisturbanceConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.world.conditions import FlightConditions

SEED = 0
"""Seeds the flight's start and the pilot (a mission seeds both with its one seed)."""
AGENT_COMMAND = 0.4
"""The policy's constant command (+ turns left): the pilot must take over again and again."""
CONDITIONS = FlightConditions(preset="mixed", row=2, row_length=14.0)
"""A 13.7 m row (whole tree spacings): longer than the last take-over, at x ≈ 11.6 m."""
SIM = SimConfig(image_width=32, image_height=32, disturbances=DisturbanceConfig(gust_std=0.0))
VEHICLE_TOLERANCE_TICKS = 2
"""How far the vehicle's take-over and hand-back times may be from the simulated loop's, ticks.

The vehicle decides with the same step, in the tick it receives its messages, and switches mode
in that tick (the pilot's switch is the vehicle's own, not a message), so in this rig its records
come out equal. What can differ: a setpoint that reaches the vehicle's socket a tick late on a
loaded machine (the one before flies that tick: equal here, the policy's command is constant), and
the height each mode holds (PX4 takes the height at every mode switch, the env holds the flight's
height), which moves the drone by far less than a tick's travel. Two ticks (67 ms) leave room
for both; a drift in the take-over rules, thresholds or delays moves a take-over by several.
"""


@pytest.fixture(scope="module")
def reference() -> FlightLog:
    """The flight in the simulated loop."""
    env = OrchardRowEnv(sim_config=SIM, conditions=CONDITIONS)
    try:
        log = fly(env, ConstantController(AGENT_COMMAND), SimulatedPilot(seed=SEED), seed=SEED)
    finally:
        env.close()
    takeovers = [t for t in log.takeovers if not t.collision]
    assert log.outcome == "complete" and len(takeovers) >= 2, log.summary()
    assert not math.isnan(takeovers[0].handback_s)  # a hand-back to compare too
    return log


def _records(log: FlightLog) -> list[dict[str, Any]]:
    return [t.as_dict() for t in log.takeovers]


def test_a_teleop_row_with_the_simulated_pilot_records_the_same_takeovers(reference, monkeypatch):
    from orchardnav.teleop import devices, window
    from orchardnav.teleop.session import fly_row

    devices.require_pygame()
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = OrchardRowEnv(sim_config=SIM, conditions=CONDITIONS)
    w = window.Window()
    try:
        summary = fly_row(env, w, devices.KeyboardReader(SIM.ctrl_dt, steer=False), SimulatedPilot(seed=SEED),
                          ConstantController(AGENT_COMMAND), seed=SEED, realtime=False)
    finally:
        w.close()
        env.close()
    assert summary["takeover_records"] == _records(reference)
    assert summary["takeovers"] == reference.interventions
    log = summary["log"]
    assert np.array_equal(log.pilot, reference.pilot)
    for a, b in zip(log.takeovers, reference.takeovers, strict=True):
        assert np.array_equal(a.frame, b.frame)


class _NoRowEnd:
    """A row-end detector that never fires: the lane ends at the geofence."""

    def reset(self) -> None:
        pass

    def update(self, obs: Any) -> bool:
        return False


def test_a_one_lane_block_mission_records_the_same_takeovers(reference):
    cfg = BlockConfig(conditions=CONDITIONS, plan=PlanConfig(lanes=(CONDITIONS.row,)), sim=SIM)
    result, _ = fly_block(ConstantController(AGENT_COMMAND), _NoRowEnd(), cfg, seed=SEED)
    (row,) = result.summary()["rows"]
    assert row["outcome"] == "complete"
    # the lane ends 3 m past its last trunk (the geofence), the row flight at the row's end
    # margin: the records of whichever flew on are compared while both flew
    end = min(row["time_s"], reference.time)
    got = [r for r in row["takeovers"] if r["time_s"] < end]
    want = [r for r in _records(reference) if r["time_s"] < end]
    assert got and got == want
    assert row["interventions"] == len(row["takeovers"])


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_simulated_vehicle_records_the_same_takeovers_over_mavlink(reference):
    from orchardnav.deploy.autopilot import AUTOPILOTS, PX4_SETPOINT_MASK
    from orchardnav.deploy.link import mav, mavutil
    from orchardnav.deploy.vehicle import SimVehicle

    port = _free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
    v = SimVehicle(f"udpout:127.0.0.1:{port}", CONDITIONS, SIM, pilot=PilotConfig(), seed=SEED, in_air=True,
                   log=lambda line: None)
    try:
        # in the air at the row's entrance, moving as an env's flight starts (the vehicle hovers)
        sim = v.sim
        yaw = float(sim.drone_state().rpy[2])
        sim.data.qvel[:3] = (sim.speed * math.cos(yaw), sim.speed * math.sin(yaw), 0.0)
        v.status("ready")  # the client (udpin) learns where the vehicle is
        assert client.recv_match(type="STATUSTEXT", blocking=True, timeout=2.0) is not None
        yaw_rate_ned = -AGENT_COMMAND * math.radians(SIM.max_yaw_rate_deg)  # NED: + turns right

        def setpoint() -> None:  # the agent's command, as the onboard loop sends it (body frame)
            client.mav.set_position_target_local_ned_send(
                0, 1, 1, mav.MAV_FRAME_BODY_NED, PX4_SETPOINT_MASK, 0.0, 0.0, 0.0, sim.speed, 0.0, 0.0,
                0.0, 0.0, 0.0, 0.0, yaw_rate_ned)

        setpoint()
        params = AUTOPILOTS["px4"].set_mode_params("OFFBOARD")
        client.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, *params,
                                     *[math.nan] * (7 - len(params)))
        dt, k = SIM.ctrl_dt, 0
        deadline = time.monotonic() + 120.0
        while v.state.armed and v.state.mode != "AUTO.LAND" and time.monotonic() < deadline:
            select.select([v.link.conn.port], [], [], 0.05)  # what the client sent is there
            v.tick(k * dt)
            k += 1
            while client.recv_match(blocking=False) is not None:
                pass
            setpoint()
        assert v.state.mode == "AUTO.LAND" and not v.state.crashed, v.summary()
        got = [t for t in v.shared_control.finish(sim) if not t.collision]
    finally:
        v.close()
        client.close()
    want = [t for t in reference.takeovers if not t.collision]
    assert len(got) == len(want) == v.state.takeovers
    assert v.state.handbacks == sum(not math.isnan(t.handback_s) for t in got)
    tol = VEHICLE_TOLERANCE_TICKS * SIM.ctrl_dt + 1e-9
    reach = VEHICLE_TOLERANCE_TICKS * SIM.ctrl_dt * CONDITIONS.speed + 0.01  # m
    for g, w in zip(got, want, strict=True):
        assert g.rules == w.rules
        assert abs(g.time_s - w.time_s) <= tol, (g.as_dict(), w.as_dict())
        assert math.isnan(g.handback_s) == math.isnan(w.handback_s)
        assert math.isnan(w.handback_s) or abs(g.handback_s - w.handback_s) <= tol
        assert math.dist(g.xy_world, w.xy_world) <= reach
