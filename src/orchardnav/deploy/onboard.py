"""The onboard loop (``orchardnav fly``): camera and telemetry in, the policy's yaw rate out over
MAVLink at 30 Hz, the pilot's take-overs and hand-backs followed, every tick recorded.

Each tick:

1. read what the autopilot sent (`MavLink.poll`) and the newest camera frame;
2. the watchdog's verdict (`orchardnav.deploy.watchdog`): no HEARTBEAT for 1 s → send nothing
   (the autopilot's own failsafe has it); a frame older than 100 ms, stale telemetry or an
   inference overrun → yaw rate 0 and no forward speed (hold);
3. who may fly (`orchardnav.deploy.authority`): whether to stream at all (not while a failsafe
   is pending), whether the policy's command flies (after a hand-over the loop saw), the tick's
   label, and a hand-back to ask for;
4. the policy's command from the frame and the state (`frames.policy_state`), and the setpoint
   (`Autopilot.setpoint`): height held where the policy took over, forward at ``speed``; while
   the policy does not fly, a setpoint that holds where the vehicle is, so the pilot can hand
   over;
5. with a recorder, the tick the authority labels: frame, state, the command that flew (the
   policy's, or while the pilot flies the measured yaw rate, also recorded as
   ``pilot_command``), ``controlled_by``, and the policy's own command in the extra column
   ``agent_command``. Ticks in other modes (take-off, landing, RTL), in a failsafe, with a
   stale RC switch, and without a fresh frame are not data and are not recorded.

With a risk monitor, a STATUSTEXT warning goes to the ground station while its alarm is on and
the agent flies; at or above a second threshold (``hold_risk``) the drone holds position, the
ground station told why, until the score drops or the pilot takes over.

With a mission (`orchardnav.deploy.mission.MissionLegs`, ``orchardnav fly --mission``) the loop
flies a whole block: each new frame in a lane goes to the row-end detector too; when the lane
ends, the turn into the next one goes out as position and heading setpoints
(`autopilot.position_setpoint`) until it is done and the policy flies the next lane. Turn ticks
are not recorded (they are the planner's, not data). After the last lane the loop stops.

It streams for ``stream_s`` (> 1 s) before asking for the agent mode once (`ModeRequest`: the
answer read, retried while temporarily rejected), in the air above ``min_height``; after that
the mode is the pilot's to switch. It stops on `stop` (SIGINT), at ``max_time_s``, or when the
vehicle disarms after it flew, leaving the vehicle in the hand-back mode (PX4 POSCTL, ArduPilot
LOITER).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from orchardnav.controller import Controller
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.deploy import frames as F
from orchardnav.deploy.authority import Authority, AuthorityConfig, Decision
from orchardnav.deploy.autopilot import Autopilot, Setpoint, position_setpoint
from orchardnav.deploy.camera import CameraSource
from orchardnav.deploy.connect import connect, heartbeat_mode, vehicle_view
from orchardnav.deploy.link import MavLink, mav
from orchardnav.deploy.mode_request import PENDING, ModeRequest
from orchardnav.deploy.onboard_config import OnboardConfig, OnboardSummary
from orchardnav.deploy.watchdog import FLY, HOLD, STOP, Verdict, Watchdog, pilot_command
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, MAX_YAW_RATE_DEG, OBS_IMAGE, OBS_STATE, PILOT
from orchardnav.pacing import Pacer
from orchardnav.tick import Tick

AGENT_COMMAND = "agent_command"
"""Extra column: the policy's command on every recorded tick, also while the pilot flies."""
RISK_SCORE = "risk_score"
"""Extra column, with a risk monitor: its alarm score on every recorded tick."""


class OnboardLoop:
    """The loop over one link, one camera and one controller.

    Args:
        link: connected to the autopilot.
        camera: the front camera.
        controller: the policy (`orchardnav.controller.Controller`).
        autopilot: `AUTOPILOTS` entry.
        cfg: settings.
        recorder: where ticks go (an episode is begun and ended here), or None.
        meta: the recorded episode's metadata.
        log: where status lines go.
        monitor: a risk monitor (`orchardnav.models.monitor.RiskMonitor`: ``reset()``,
            ``score(obs)``, ``alarm(score)``) that scores every new frame (recorded as
            ``risk_score``); when it alarms while the agent flies, a STATUSTEXT warning goes to
            the ground station (again every ``cfg.warn_every_s`` while it stays on). Its time
            counts in the inference watchdog's.
        mission: a whole-block mission (`orchardnav.deploy.mission.MissionLegs`), or None: the
            policy flies on until stopped.
    """

    def __init__(self, link: MavLink, camera: CameraSource, controller: Controller, autopilot: Autopilot,
                 cfg: OnboardConfig | None = None, recorder: Recorder | None = None,
                 meta: EpisodeMeta | None = None, log: Callable[[str], None] = print,
                 monitor: Any = None, mission: Any = None) -> None:
        self.link, self.camera, self.controller, self.autopilot = link, camera, controller, autopilot
        self.monitor, self.mission = monitor, mission
        self.cfg = cfg or OnboardConfig()
        self.recorder, self.meta, self.log = recorder, meta, log
        self.watchdog = Watchdog(self.cfg.watchdog)
        self.stop_event = threading.Event()
        self.summary = OnboardSummary()
        self._start = time.monotonic()
        self._last_sent: float | None = None
        self._granted = False
        self.authority: Authority | None = None

    def stop(self) -> None:
        """Ask the loop to stop cleanly at its next tick (safe from a signal handler)."""
        self.stop_event.set()

    def _event(self, what: str) -> None:
        self.summary.events.append((time.monotonic() - self._start, what))
        self.log(what)

    # -- setting up ----------------------------------------------------------------------------

    def connect(self) -> None:
        """Wait for the autopilot, its telemetry and the camera; arm and take off if asked
        (`orchardnav.deploy.connect`)."""
        self._granted = connect(self.link, self.camera, self.autopilot, self.cfg, self._event)

    # -- one tick ------------------------------------------------------------------------------

    @staticmethod
    def _state(att: Any, pos: Any) -> np.ndarray:
        """The policy state (6,) from this tick's ATTITUDE and LOCAL_POSITION_NED."""
        return F.policy_state(att.roll, att.pitch, att.yaw, att.yawspeed, (pos.vx, pos.vy, pos.vz), pos.z)

    def _send(self, att: Any, pos: Any, yaw_rate_flu: float, speed: float, z_hold: float) -> None:
        sp = self.autopilot.setpoint(float(att.yaw), speed, z_hold, float(pos.z), yaw_rate_flu)
        self._send_setpoint(sp, speed)

    def _send_setpoint(self, sp: Setpoint, speed: float) -> None:
        t = self.link.target
        self.link.mav.set_position_target_local_ned_send(
            self.link.time_boot_ms(), t[0], t[1], sp.frame, sp.type_mask, sp.x, sp.y, sp.z,
            sp.vx, sp.vy, sp.vz, 0.0, 0.0, 0.0, sp.yaw, sp.yaw_rate)
        now = time.monotonic()
        self._last_sent = now
        self.summary.setpoints.append((now - self._start, speed, sp.yaw_rate))

    def _mission_frame(self, obs: dict, pos: Any) -> bool:
        """A new frame in a lane for the mission; True when the mission is complete."""
        from orchardnav.deploy.mission import DONE

        m = self.mission
        lane = m.plan.rows[m.index].lane
        if not m.watch_row(obs, np.array([float(pos.y), float(pos.x)])):
            return False
        self.summary.lanes_done += 1
        self._event(f"mission: lane {lane} ended by the {m.ended_by[-1]}"
                    + ("; mission complete" if m.phase == DONE else "; the planner turns"))
        return m.phase == DONE

    def _turn_setpoint(self, pos: Any, z_hold: float) -> Setpoint | None:
        """On a mission's turn, the position setpoint that leads round it; None off a turn (the
        turn just done: the policy flies the next lane, its memory forgotten)."""
        from orchardnav.deploy.mission import TURN

        m = self.mission
        if m is None or m.phase != TURN:
            return None
        target = m.turn_target(np.array([float(pos.y), float(pos.x)]))
        if target is None:
            self._event(f"mission: the policy flies lane {m.plan.rows[m.index].lane}")
            self.controller.reset()
            return None
        east, north, yaw_enu = target
        self.summary.turn_ticks += 1
        return position_setpoint(north, east, z_hold, F.yaw_ned(yaw_enu))

    def run(self) -> OnboardSummary:
        """Fly until stopped; returns the summary (the episode is ended whatever happens)."""
        c, s, link, ap = self.cfg, self.summary, self.link, self.autopilot
        pacer = Pacer(1.0 / c.rate_hz)
        self._start = start = pacer.due
        rules = AuthorityConfig(c.min_height, c.rc_threshold if c.rc_channel else None)
        self.authority = Authority(ap, rules, event=self._event, granted=self._granted, took_off=c.arm)
        verdict = Verdict(FLY)
        last_who, last_mode, agent_before = "", "", False
        z_hold: float | None = None
        streaming_since: float | None = None
        engage: ModeRequest | None = None
        hand_back: ModeRequest | None = None
        engaged, flew = not c.engage, False
        last_heartbeat_sent = -math.inf
        last_frame_id = -1
        command, risk, last_warned, risk_hold = 0.0, math.nan, -math.inf, False
        if self.recorder is not None:
            columns = (AGENT_COMMAND, RISK_SCORE) if self.monitor is not None else (AGENT_COMMAND,)
            self.recorder.begin_episode(self.meta or EpisodeMeta(source="mavlink"), extra_columns=columns)
        self.controller.reset()
        if self.monitor is not None:
            self.monitor.reset()
        try:
            while True:
                now = time.monotonic()
                if self.stop_event.is_set():
                    s.outcome = "stopped"
                    break
                if c.max_time_s is not None and now - start >= c.max_time_s:
                    s.outcome = "time limit"
                    break
                link.poll()
                if now - last_heartbeat_sent >= 1.0:
                    link.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                            mav.MAV_STATE_ACTIVE)
                    last_heartbeat_sent = now
                latest = self.camera.latest()
                frame_time = None if latest is None else latest[1]
                v = self.watchdog.check(now, frame_time, link.telemetry.times.get("HEARTBEAT"))
                tele_age = max(link.telemetry.age(name, now) for name in ("ATTITUDE", "LOCAL_POSITION_NED"))
                if v.action == FLY and tele_age > c.telemetry_timeout_s:
                    v = Verdict(HOLD, f"telemetry stale: {tele_age:.2f} s old "
                                      f"(limit {c.telemetry_timeout_s:g} s)")
                if v.action != verdict.action:
                    self._event(f"watchdog: {v.action}" + (f" ({v.reason})" if v.reason else ""))
                verdict = v
                s.ticks += 1
                if v.action == STOP:
                    s.stop_ticks += 1
                    pacer.tick()
                    continue
                view = vehicle_view(self.link, self.autopilot, self.cfg, now)
                mode, armed = view.mode, view.armed
                if mode != last_mode:
                    self._event(f"mode {mode}" + (" (armed)" if armed else ""))
                    last_mode = mode
                flying = armed and (mode == ap.agent_mode or mode in ap.pilot_modes)
                flew = flew or flying
                if flew and not armed:
                    s.outcome = "disarmed"
                    break
                d = self.authority.step(view, now, self._last_sent)
                if d.request is not None and (hand_back is None or hand_back.status != PENDING):
                    hand_back = ModeRequest(link, d.request, ap.set_mode_params(d.request), now, tries=3,
                                            event=self._event)
                if hand_back is not None:
                    hand_back.poll(now)
                att, pos = link.telemetry.get("ATTITUDE"), link.telemetry.get("LOCAL_POSITION_NED")
                state = self._state(att, pos)
                if d.agent and not agent_before:  # a hand-over: hold the height it came at
                    z_hold = -c.height if c.height is not None else float(pos.z)
                    self._event(f"the policy flies, holding {-z_hold:.2f} m")
                agent_before = d.agent
                who = AGENT if d.agent else PILOT if mode in ap.pilot_modes else ""
                if flying and last_who and who and who != last_who:
                    if who == PILOT:
                        s.takeovers += 1
                    else:
                        s.handbacks += 1
                    self._event(f"{who} flies")
                if flying and who:
                    last_who = who
                new_frame = v.action == FLY and latest is not None and latest[2] != last_frame_id
                if new_frame:
                    t0 = time.perf_counter()
                    obs = {OBS_IMAGE: latest[0], OBS_STATE: state}
                    command = float(self.controller.select_action(obs))
                    if self.mission is not None and flying and self._mission_frame(obs, pos):
                        s.outcome = "mission complete"
                        break
                    if self.monitor is not None:
                        risk = float(self.monitor.score(obs))
                        last_warned = self._warn(risk, now, last_warned, d.agent)
                        risk_hold = self._risk_hold(risk, risk_hold, d.agent)
                    inference_s = time.perf_counter() - t0
                    last_frame_id = latest[2]
                    if not math.isfinite(command):
                        raise OrchardNavError(f"the controller returned {command}, not a finite command")
                    overrun = self.watchdog.check(now, frame_time, now, inference_s)
                    if overrun.action == HOLD:
                        v = overrun
                        self._event(f"watchdog: hold ({v.reason})")
                steers = d.agent and z_hold is not None and v.action == FLY
                turn = self._turn_setpoint(pos, z_hold) if steers else None
                if d.stream:
                    self._stream(d, v, turn, att, pos, command, z_hold, risk_hold)
                    if streaming_since is None:
                        streaming_since = now
                else:
                    s.silent_ticks += 1
                    streaming_since = None
                streamed = 0.0 if streaming_since is None else now - streaming_since
                ready = v.action == FLY and streamed >= c.stream_s
                if not engaged and ready and self.authority.may_engage(view):
                    engage = ModeRequest(link, ap.agent_mode, ap.set_mode_params(ap.agent_mode), now,
                                         tries=c.engage_tries, event=self._event)
                    self._event(f"asked for {ap.agent_mode}")
                    engaged = True
                if engage is not None and engage.status == PENDING and engage.poll(now) != PENDING:
                    s.engage = engage.reason or engage.status
                if flying:
                    s.agent_ticks += who == AGENT
                    s.pilot_ticks += who == PILOT
                if self.recorder is not None and d.label and new_frame and v.action == FLY and turn is None:
                    measured = -float(att.yawspeed)  # FRD → FLU
                    pcmd = pilot_command(measured) if d.label == PILOT else math.nan
                    flown = command if d.label == AGENT else pcmd
                    extra = {AGENT_COMMAND: command}
                    if self.monitor is not None:
                        extra[RISK_SCORE] = risk
                    self.recorder.append(Tick(latest[1], latest[0], state, flown, d.label, pcmd), extra=extra)
                    s.recorded += 1
                pacer.tick()
        finally:
            self._finish()
        return s

    def _stream(self, d: Decision, v: Verdict, turn: Setpoint | None, att: Any, pos: Any, command: float,
                z_hold: float | None, risk_hold: bool) -> None:
        """This tick's setpoint: the turn's, the policy's, or a hold (where the vehicle is, when the
        policy does not fly: never a height it was not flown at)."""
        c = self.cfg
        if turn is not None:
            self._send_setpoint(turn, c.speed)
        elif d.agent and z_hold is not None and v.action == FLY and not risk_hold:
            self._send(att, pos, math.radians(MAX_YAW_RATE_DEG) * command, c.speed, z_hold)
        else:
            self.summary.hold_ticks += 1
            self._send(att, pos, 0.0, 0.0, z_hold if d.agent and z_hold is not None else float(pos.z))

    def _warn(self, risk: float, now: float, last_warned: float, agent_flies: bool) -> float:
        """Warn the ground station (STATUSTEXT, severity WARNING) when the monitor alarms while
        the agent flies, at most every ``cfg.warn_every_s``; returns when it last warned."""
        if not (agent_flies and self.monitor.alarm(risk)):
            return -math.inf  # the alarm is off: the next one warns at once
        if now - last_warned < self.cfg.warn_every_s:
            return last_warned
        text = f"orchardnav: risk {risk:.3g}, take over?"
        self.link.mav.statustext_send(mav.MAV_SEVERITY_WARNING, text.encode()[:50])
        self.summary.warnings += 1
        self._event(f"monitor: {text}")
        return now

    def _risk_hold(self, risk: float, holding: bool, agent_flies: bool) -> bool:
        """Whether the drone holds position for the monitor's second threshold from this frame
        on; entering the hold tells the ground station why (STATUSTEXT, severity CRITICAL)."""
        limit = self.cfg.hold_risk
        hold = limit is not None and agent_flies and risk >= limit
        if hold and not holding:
            text = f"orchardnav: risk {risk:.3g}, holding: take over"
            self.link.mav.statustext_send(mav.MAV_SEVERITY_CRITICAL, text.encode()[:50])
            self.summary.risk_holds += 1
            self._event(f"monitor: {text}")
        elif holding and not hold:
            self._event("monitor: risk below the hold threshold, the agent flies on")
        return hold

    def _finish(self) -> None:
        """Hand the vehicle back (hold mode) if the agent had it, and end the episode."""
        s = self.summary
        try:
            hb = self.link.telemetry.get("HEARTBEAT")
            if hb is not None:
                mode, armed = heartbeat_mode(hb, self.autopilot)
                if armed and mode == self.autopilot.agent_mode:
                    self.link.command(mav.MAV_CMD_DO_SET_MODE,
                                      *self.autopilot.set_mode_params(self.autopilot.hand_back_mode))
                    self._event(f"handed back: asked for {self.autopilot.hand_back_mode}")
        finally:
            if self.recorder is not None and self.recorder.episode_id is not None:
                self.recorder.end_episode(extra={"outcome": s.outcome or "error", "takeovers": s.takeovers,
                                                 "handbacks": s.handbacks})
