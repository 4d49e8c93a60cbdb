"""The simulator as a PX4 vehicle over MAVLink (``orchardnav sim serve``), paced in real time.

One MuJoCo flight down a row, flown by what a PX4 quadrotor would do with the messages it gets:

* **Telemetry** (system 1, component 1): ``HEARTBEAT`` at 1 Hz (PX4, quadrotor, ``custom_mode``
  with PX4's main and sub mode), ``SYS_STATUS`` and ``EXTENDED_SYS_STATE`` at 1 Hz, and each
  control tick ``ATTITUDE``, ``LOCAL_POSITION_NED``, ``ALTITUDE`` and ``RC_CHANNELS`` (rates
  changeable with ``MAV_CMD_SET_MESSAGE_INTERVAL``). ``AUTOPILOT_VERSION`` and ``HOME_POSITION``
  on request (``MAV_CMD_REQUEST_MESSAGE``), parameters through the parameter protocol.
* **Commands**, each answered with ``COMMAND_ACK``: arm/disarm, takeoff, land, set mode,
  message intervals and requests; others ``UNSUPPORTED``.
* **Offboard and the modes as PX4 applies them** (`orchardnav.deploy.px4_rules`): OFFBOARD is
  accepted only while setpoints arrive (the last within ``COM_OF_LOSS_T``, so one setpoint and
  then the mode switch, as MAVSDK's ``offboard.start()`` does, is enough), disarmed too; a mode
  that cannot run now is TEMPORARILY_REJECTED; with no setpoint for ``COM_OF_LOSS_T`` the
  ``COM_OBL_RC_ACT`` action runs as a failsafe (HEARTBEAT CRITICAL; CURRENT_MODE keeps OFFBOARD
  as the intended mode) and clears when setpoints resume, unless the pilot chose a mode since;
  ``COM_RC_OVERRIDE`` lets the sticks take over.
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

It starts disarmed on the ground at the row's entrance (``in_air``: armed at flight height) and
takes off in AUTO.TAKEOFF to ``NAV_TAKEOFF``'s altitude. Simplified: the land detector is the
height; landing stops the vehicle where it is.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from orchardnav.deploy import px4_rules as R
from orchardnav.deploy import vehicle_flight as VF
from orchardnav.deploy.camera import FrameServer
from orchardnav.deploy.link import MavLink, mav
from orchardnav.deploy.vehicle_telemetry import HOME, STREAMS, handle_param, send_message
from orchardnav.pacing import Pacer
from orchardnav.pilot.shared_control import PilotConfig, SimulatedPilot
from orchardnav.pilot.step import SharedControl
from orchardnav.sim.config import SimConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.world.conditions import FlightConditions

FLYING_MODES = ("OFFBOARD", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "AUTO.LOITER", "AUTO.TAKEOFF",
                "AUTO.LAND", "AUTO.RTL")
"""PX4 modes the vehicle flies (the stick modes all fly as POSCTL)."""
STICK_MODES = ("POSCTL", "ALTCTL", "MANUAL", "STABILIZED")
"""Modes in which the transmitter's sticks fly."""
AIRBORNE_HEIGHT = 0.3
"""Above this height, m, the vehicle is in the air (PX4's land detector, simplified)."""
PARAMS = R.PARAMS


@dataclass
class Faults:
    """Faults to inject, as a pulled cable would: set them on a running vehicle."""

    camera_stalled: bool = False
    """No camera frames go out."""
    heartbeat_stopped: bool = False
    """No HEARTBEAT goes out (the link looks lost to the client)."""
    rc_lost: bool = False
    """No RC_CHANNELS goes out (the receiver's stream stopped)."""
    position_invalid: bool = False
    """The local position estimate is not valid (no GPS or flow lock): modes that need it are
    refused, arming in them too. LOCAL_POSITION_NED still goes out (its height stays valid)."""


@dataclass
class VehicleState:
    """What the vehicle knows of itself besides the physics."""

    mode: str = "AUTO.LOITER"
    intended_mode: str = "AUTO.LOITER"
    """The mode the pilot (or a command) chose last: a failsafe changes `mode`, not this."""
    failsafe: bool = False
    """A failsafe holds the vehicle in a mode the pilot did not choose (HEARTBEAT CRITICAL)."""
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
        in_air: start armed in the air in POSCTL at the flight's height, as after the pilot's
            take-off; else disarmed on the ground at the row's entrance.
        log: where status lines go.
        block: a whole block is flown (``orchardnav fly --mission``): no landing past the row's
            end, and the pilot watches whichever lane the drone is in, either way, and not in
            the headland.
        signing_key: the MAVLink 2 signing key (`orchardnav.deploy.signing`): unsigned and
            wrongly signed messages are refused, as PX4 does with a key set; None: no signing.
        allow_remote: the address need not be a loopback one (`orchardnav.deploy.link`).
    """

    def __init__(self, url: str, conditions: FlightConditions, sim_config: SimConfig | None = None,
                 pilot: PilotConfig | None = None, seed: int = 0, camera_out: str | None = None,
                 in_air: bool = False, log: Callable[[str], None] = print, block: bool = False,
                 signing_key: bytes | None = None, allow_remote: bool = False) -> None:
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
        if not in_air:
            self.sim.rest_on_ground()
        self.pilot = SimulatedPilot(pilot, seed=seed, ctrl_dt=self.cfg.ctrl_dt) if pilot else None
        self.shared_control = SharedControl(self.pilot) if self.pilot else None
        """Who flies while the shared flight is on (`_pilot`); its ``finish()``: the take-overs."""
        if self.shared_control is not None:
            self.shared_control.reset()
        self.params = {k: v for k, (v, _) in PARAMS.items()}
        self.params["MIS_TAKEOFF_ALT"] = conditions.height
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
                                                          "HOME_POSITION", "CURRENT_MODE")})
        self.intervals[STREAMS["GLOBAL_POSITION_INT"]] = 0.2
        self._default_intervals = dict(self.intervals)
        self._sent: dict[int, float] = {}
        self.link = MavLink(url, source_system=1, source_component=1, signing_key=signing_key,
                            allow_remote=allow_remote)
        self.camera = FrameServer(camera_out) if camera_out else None
        self._boot = time.monotonic()
        self._home_xy = (float(self.sim.data.qpos[0]), float(self.sim.data.qpos[1]))
        if in_air:
            self.state.armed = self.state.in_air = True
            self.state.intended_mode = "POSCTL"
            self._enter("POSCTL")

    # -- modes ---------------------------------------------------------------------------------

    def _enter(self, mode: str) -> None:
        """Fly ``mode`` from now on, holding where the vehicle is (a failsafe's too)."""
        s = self.state
        if mode != s.mode:
            self.log(f"mode {s.mode} → {mode}")
        s.mode = mode
        pos = self.sim.data.qpos
        s.hold_xy = (float(pos[0]), float(pos[1]))
        if mode not in ("AUTO.TAKEOFF", "AUTO.RTL"):
            s.hold_height = float(pos[2])

    def offboard_alive(self, now: float) -> bool:
        """Setpoints arrive: the last came within ``COM_OF_LOSS_T``."""
        return now - self.state.setpoint_time <= self.params["COM_OF_LOSS_T"]

    def request_mode(self, mode: str, now: float) -> int:
        """Switch mode as PX4 would (`px4_rules.mode_change`), by the pilot's or a command's choice:
        it becomes the intended mode and clears a failsafe. Returns a ``MAV_RESULT``."""
        if mode not in FLYING_MODES:
            return mav.MAV_RESULT_UNSUPPORTED
        s = self.state
        result, why = R.mode_change(mode, crashed=s.crashed, offboard_alive=self.offboard_alive(now),
                                    position_valid=not self.faults.position_invalid)
        if result != mav.MAV_RESULT_ACCEPTED:
            self.status(why, mav.MAV_SEVERITY_WARNING)
            return result
        s.intended_mode, s.failsafe = mode, False
        self._enter(mode)
        return mav.MAV_RESULT_ACCEPTED

    def take_off(self, altitude_amsl: float) -> int:
        """``MAV_CMD_NAV_TAKEOFF``: AUTO.TAKEOFF to ``altitude_amsl`` m (NaN: ``MIS_TAKEOFF_ALT``
        above home), then AUTO.LOITER there, as PX4 does; a ``MAV_RESULT``."""
        s = self.state
        if not s.armed:
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        result = self.request_mode("AUTO.TAKEOFF", -math.inf)
        if result == mav.MAV_RESULT_ACCEPTED:
            default = self.params["MIS_TAKEOFF_ALT"]
            target = altitude_amsl - HOME[2] if math.isfinite(altitude_amsl) else default
            s.hold_height = max(float(target), AIRBORNE_HEIGHT + 0.2)
            self.log(f"take-off to {s.hold_height:.2f} m")
        return result

    def move_sticks(self, yaw: float, pitch: float) -> None:
        """A person at the transmitter: yaw and pitch sticks in [-1, 1] (PX4's ``COM_RC_OVERRIDE``
        decides whether that takes control; in a stick mode they fly)."""
        self.state.yaw_stick, self.state.pitch_stick = float(yaw), float(pitch)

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
            result = self._command(int(msg.command), params, now, float(raw[6]))
            self.link.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                           msg.get_srcComponent())
        elif name == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
            self.status_received.append((now, int(msg.severity), text.rstrip("\x00")))
            self.log(f"ground station: {text}")
        elif name == "SET_MODE":
            custom = int(msg.custom_mode)
            mode = R.set_mode_target(msg.base_mode, (custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
            if mode is not None:
                self.request_mode(mode, now)
        elif name.startswith("PARAM_"):
            handle_param(self, msg)

    def _command(self, cmd: int, p: list[float], now: float, param7: float = math.nan) -> int:
        """A ``COMMAND_LONG``'s ``MAV_RESULT``; ``p`` with NaN as 0, ``param7`` as sent."""
        s = self.state
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                valid = not self.faults.position_invalid
                result, why = R.arming(s.mode, crashed=s.crashed, position_valid=valid)
                if result != mav.MAV_RESULT_ACCEPTED:
                    self.status(why, mav.MAV_SEVERITY_CRITICAL)
                    return result
                s.armed = True
                self.log("armed")
                return mav.MAV_RESULT_ACCEPTED
            if s.in_air and int(p[1]) != R.FORCE_DISARM:
                return mav.MAV_RESULT_DENIED  # PX4 disarms in the air only when forced
            s.armed = s.in_air = False
            self.log("disarmed")
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            return self.take_off(param7)
        if cmd == mav.MAV_CMD_NAV_LAND:
            return self.request_mode("AUTO.LAND", now)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            mode = R.set_mode_target(p[0], p[1], p[2])
            if mode is None:
                self.status("Mode change denied: no custom mode (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)",
                            mav.MAV_SEVERITY_WARNING)
                return mav.MAV_RESULT_DENIED
            return self.request_mode(mode, now)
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
        """Send message ``msg_id`` now (`vehicle_telemetry.send_message`); False: not one it sends."""
        return send_message(self, msg_id)

    def _telemetry(self, now: float) -> None:
        for msg_id, interval in self.intervals.items():
            if now - self._sent.get(msg_id, -math.inf) >= interval - 1e-3:
                self._sent[msg_id] = now
                self._send_now(msg_id)

    # -- flight --------------------------------------------------------------------------------

    def _pilot(self, now: float) -> None:
        """The simulated pilot: who flies is decided by the shared-control step
        (`orchardnav.pilot.step.SharedControl`), as in every simulated flight; the vehicle acts on
        it by mode switches: a take-over is the switch to POSCTL and the yaw stick, a hand-back
        the switch to OFFBOARD, which PX4 grants only while setpoints arrive (until then the pilot
        keeps the drone and the hand-back waits). The step runs while the shared flight is on (in
        OFFBOARD, or the pilot flying after a take-over); ``self.shared_control.finish()`` gives
        its take-over records (flight time `OrchardSim.time`, s; world ENU, m)."""
        s, sim = self.state, self.sim
        in_lane = self._lane_of_block() if self.block else True
        if self.pilot is None or not s.in_air or not in_lane:  # the headland: the planner's turn
            return
        control = self.shared_control
        assert control is not None
        if s.mode == "OFFBOARD" or s.pilot_flying:
            alive = self.offboard_alive(now)
            tick = control.step(sim, can_hand_back=alive)
            if tick.pilot and not s.pilot_flying:
                s.pilot_flying, s.takeovers = True, s.takeovers + 1
                self.request_mode("POSCTL", now)
            elif not tick.pilot and s.pilot_flying and alive and \
                    self.request_mode("OFFBOARD", now) == mav.MAV_RESULT_ACCEPTED:
                s.pilot_flying, s.handbacks = False, s.handbacks + 1
            if s.pilot_flying:
                s.yaw_stick = tick.pilot_command
                s.pitch_stick = self.conditions.speed / self.params["MPC_VEL_MANUAL"]
                return
        s.yaw_stick = s.pitch_stick = 0.0

    def _lane_of_block(self) -> bool:
        """In a block: put the pilot's watch on the lane the drone is in, the way it flies (the
        shared control starts afresh there); False in the headland."""
        sim, d = self.sim, self.sim.drone_state()
        x, y = float(d.pos[0]), float(d.pos[1])
        if not self._block_x[0] - 0.5 <= x <= self._block_x[1] + 0.5:
            return False
        lane = min(max(int(math.floor(y / sim.spec.row_spacing)), 0), sim.spec.n_lanes - 1)
        direction = 1 if math.cos(float(d.rpy[2])) >= 0.0 else -1
        if (lane, direction) != (sim.lane, sim.direction):
            sim.enter_lane(lane, direction)
            if self.shared_control is not None:
                self.shared_control.reset()
            self.log(f"lane {lane}, flown {'+x' if direction == 1 else '-x'}")
        return True

    def _failsafe(self, now: float) -> None:
        """PX4's offboard-loss failsafe (``COM_OBL_RC_ACT``) and its clearing, and the sticks'
        override (``COM_RC_OVERRIDE``)."""
        s, alive = self.state, self.offboard_alive(now)
        if s.mode == "OFFBOARD" and not alive:
            action = R.offboard_loss_action(self.params["COM_OBL_RC_ACT"])
            self.status(f"Offboard lost: no setpoint for {self.params['COM_OF_LOSS_T']:g} s, {action}",
                        mav.MAV_SEVERITY_WARNING)
            s.failsafe = True
            if action in ("TERMINATE", "DISARM"):
                s.crashed = s.crashed or s.in_air
                s.armed = s.in_air = False
                self._enter("AUTO.LOITER")
                self.status(f"{action}: motors stopped" + (" in the air: crashed" if s.crashed else ""),
                            mav.MAV_SEVERITY_EMERGENCY)
            else:
                self._enter(action)
        elif s.armed and R.offboard_loss_clears(s.failsafe, s.intended_mode, alive):
            s.failsafe = False
            self._enter("OFFBOARD")
            self.status("Offboard setpoints again: OFFBOARD", mav.MAV_SEVERITY_INFO)
        deflection = max(abs(s.yaw_stick), abs(s.pitch_stick))
        override = R.sticks_take_over(s.mode, self.params["COM_RC_OVERRIDE"], deflection,
                                      self.params["COM_RC_STICK_OV"])
        if override and s.armed and not s.pilot_flying:
            self.status(f"Pilot took over {s.mode} using sticks: POSCTL", mav.MAV_SEVERITY_INFO)
            self.request_mode("POSCTL", now)

    def _airborne(self) -> None:
        """The land detector (simplified: the height) and the end of a take-off (PX4: AUTO.LOITER
        at its altitude)."""
        s, sim = self.state, self.sim
        height = float(sim.data.qpos[2])
        s.in_air = s.armed and height > AIRBORNE_HEIGHT
        sim.landing_gear = not s.in_air
        if s.mode == "AUTO.TAKEOFF" and height >= s.hold_height - 0.1:
            self.status("Takeoff detected, holding")
            target = s.hold_height
            s.intended_mode = "AUTO.LOITER"
            self._enter("AUTO.LOITER")
            s.hold_height = target

    def tick(self, now: float) -> None:
        """One control tick: messages in, the pilot, the failsafes, the physics, telemetry and
        camera out."""
        for msg in self.link.poll():
            self._handle(msg, now)
        s, sim = self.state, self.sim
        self._pilot(now)
        self._failsafe(now)
        flown = s.mode in ("OFFBOARD", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED")
        if not self.block and s.in_air and flown and float(sim.data.qpos[0]) > sim.end_x:
            self.status("end of the row: landing")
            s.pilot_flying = False
            self.request_mode("AUTO.LAND", now)
        if s.armed and s.mode != "AUTO.LAND":
            if s.mode == "OFFBOARD" and s.setpoint is not None:
                setpoints = VF.offboard(self)
            elif s.mode in STICK_MODES:
                setpoints = VF.sticks(self)
            elif s.mode == "AUTO.RTL":
                setpoints = VF.go_home(self)
            else:
                setpoints = VF.hold(self)
            sim.fly(*setpoints)
            if sim.collided:
                s.crashed, s.armed, s.in_air = True, False, False
                self.status("collision: crashed", mav.MAV_SEVERITY_CRITICAL)
            self._airborne()
        elif s.mode == "AUTO.LAND" and s.armed:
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
