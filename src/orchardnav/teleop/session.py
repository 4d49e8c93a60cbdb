"""Flying rows in the window in real time: a person (or the simulated pilot), maybe a policy.

Each row is one flight of the `sim.OrchardRowEnv` at its control rate (30 Hz) and, with
``--record``, one episode of a flight dataset labelled as the simulated pilot's are
(`pilot.shared_control.fly`): ``controlled_by`` says who flew each tick, ``command`` what flew,
``pilot_command`` the pilot's command (a person's: only while they fly; NaN while the policy
does), plus the column ``reaction_s`` (`REACTION_S`) and the row geometry the simulated pilot's
rules read (`pilot.fit.ROW_COLUMNS`), so that a watching pilot can be fitted to the sitting
(``--pilot fitted:DATASET``).

Real time: sim ticks are kept on the wall clock's schedule (`TickClock`), never slowed to suit
the drawing. A tick always steps the simulator (camera, physics, the policy): the recording and
the policy need every frame. What gives way is the window: a tick that ends after the next one
was due is not drawn (at least one frame in `MIN_DRAW_INTERVAL_S` is), and the ticks run back to
back until they are on schedule. When stepping alone cannot keep up, the schedule restarts once
it is `TickClock.max_lag_s` behind (the lost time is not made up in a burst nobody could steer
through), and the window shows the real-time factor ("behind real time: 0.70×"); the row's
summary keeps the factor of the whole flight. Paused time does not count.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.config import to_dict
from orchardnav.controller import Controller
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE
from orchardnav.pacing import Pacer
from orchardnav.pilot.fit import ROW_COLUMNS
from orchardnav.pilot.human import GamepadMap, HumanPilot, PilotInput
from orchardnav.pilot.shared_control import FlightLog, PilotConfig, SimulatedPilot, row_state
from orchardnav.pilot.step import SharedControl
from orchardnav.sim.config import SimConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.teleop.devices import (
    GamepadReader,
    InputReader,
    KeyboardReader,
    calibrate,
    open_joystick,
)
from orchardnav.teleop.window import View, Window
from orchardnav.tick import Tick
from orchardnav.world.conditions import FlightConditions

REACTION_S = "reaction_s"
"""Per-tick column: on the first tick after a take-over on which the person's stick is out of
its deadzone, the seconds (flight time) since the take-over; NaN on every other tick."""
PILOT_KINDS: tuple[str, ...] = ("keyboard", "gamepad", "sim")
"""Who the pilot is: a person at the keyboard or a gamepad, or the simulated pilot."""
DEMONSTRATOR: dict[str, str] = {"sim": "expert"}
"""`EpisodeMeta.controller` of a demonstration without a policy: the simulated pilot's is
``expert`` (as in `eval.rollout`); a person's is None (no controller flew)."""
MIN_DRAW_INTERVAL_S = 0.2
"""Longest the window goes undrawn while ticks run late, s."""
TRAIL_EVERY = 3
"""Ticks between the map's trail points."""


class TickClock:
    """Keeps control ticks on the wall clock's schedule (a `Pacer`) and measures how well it does.

    Tick k of a stretch is due at start + k·dt. `wait` sleeps until the next is due; late, it
    does not sleep, unless it is more than ``max_lag_s`` behind: then the schedule starts again
    from now. Pauses are left out of the real-time factor. Not ``realtime``: nothing waits
    (tests, screenshots) and there is no factor.

    Args:
        dt: control period, s.
        realtime: pace the ticks.
        max_lag_s: how far behind the schedule may fall before it restarts, s.
        span_s: the window of the recent real-time factor, s.
        clock: the wall clock, s (``time.monotonic``).
        sleep: how to wait, s (``time.sleep``).
    """

    def __init__(
        self, dt: float, realtime: bool = True, max_lag_s: float = 0.25, span_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._pacer = Pacer(dt, max_lag_s, clock, sleep)  # checks dt > 0
        self.dt, self.realtime, self.span_s = dt, realtime, span_s
        self._clock, self._sleep = clock, sleep
        self.start()

    @property
    def max_lag_s(self) -> float:
        """How far behind the schedule may fall before it restarts, s (the pacer's)."""
        return self._pacer.max_lag_s

    def start(self) -> None:
        """A new flight: the first tick is due now."""
        now = self._clock()
        self._pacer.restart()
        self._sim = 0.0
        self._flying_wall = 0.0
        self._since = now
        self._hist: deque[tuple[float, float]] = deque()  # (wall, sim) after each tick
        self._paused_at: float | None = None

    def ticked(self) -> None:
        """One tick was flown: the next is due one period after this one was."""
        now = self._clock()
        self._sim += self.dt
        self._pacer.advance()
        self._hist.append((now, self._sim))
        while len(self._hist) > 2 and now - self._hist[1][0] >= self.span_s:
            self._hist.popleft()

    def late(self) -> bool:
        """The next tick is already due (so this one is not drawn)."""
        return self.realtime and self._pacer.late()

    def wait(self) -> None:
        """Until the next tick is due (at once when late; restarting the schedule when far behind)."""
        if self.realtime:
            self._pacer.wait()

    def idle(self) -> None:
        """One frame while paused: a control period of wall time, not counted."""
        if self.realtime:
            self._sleep(self.dt)

    def pause(self) -> None:
        if self._paused_at is None:
            self._paused_at = self._clock()
            self._flying_wall += self._paused_at - self._since

    def resume(self) -> None:
        """Go on: the next tick is due now; the paused time is left out of every factor."""
        if self._paused_at is not None:
            now = self._clock()
            self._paused_at = None
            self._since = now
            self._pacer.restart()
            self._hist.clear()

    @property
    def factor(self) -> float | None:
        """Sim seconds per wall second over the last ``span_s`` (None: not paced, or too soon)."""
        if not self.realtime or len(self._hist) < 2:
            return None
        (t0, s0), (t1, s1) = self._hist[0], self._hist[-1]
        return (s1 - s0) / (t1 - t0) if t1 - t0 >= 0.5 else None

    @property
    def overall(self) -> float | None:
        """Sim seconds per wall second over the whole flight, pauses left out (None: not paced)."""
        if not self.realtime:
            return None
        wall = self._flying_wall + (0.0 if self._paused_at is not None else self._clock() - self._since)
        return self._sim / wall if wall > 0 else None


def _labels(simulated: bool, shared: bool, flying: bool, reader: InputReader) -> tuple[str, ...]:
    """(who, detail, binding, help line) for the window."""
    keys = "P: pause   R: restart row   Esc: end"
    label = reader.takeover_label
    if simulated and not shared:
        return "PILOT", "the simulated pilot demonstrates", "no policy: it flies the whole row", keys
    if simulated:
        who, detail = ("PILOT", "the simulated pilot flies") if flying else ("POLICY", "the pilot watches")
        return who, detail, "it takes over by itself", keys
    if not shared:
        return "PILOT", "you fly: no policy", "the whole row is yours", f"{reader.steering}   {keys}"
    help_line = f"{reader.steering}   {label}: take over / hand back   {keys}"
    if flying:
        return "PILOT", "you fly", f"{label}: hand back", help_line
    return "POLICY", "the policy flies", f"{label}: take over", help_line


def fly_row(
    env: OrchardRowEnv,
    window: Window,
    reader: InputReader,
    pilot: HumanPilot | SimulatedPilot,
    controller: Controller | None = None,
    seed: int = 0,
    options: dict[str, Any] | None = None,
    recorder: Recorder | None = None,
    meta: EpisodeMeta | None = None,
    realtime: bool = True,
    max_ticks: int | None = None,
    before_frame: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Fly one row in the window, tick by tick, until it ends or the person ends it.

    Every frame reads ``reader``; unless paused, it flies one control tick: the pilot's command
    (a person's stick, or the simulated pilot's) or, while the policy flies, ``controller``'s.
    The window shows the new camera frame, the map, the command and who flies.

    Args:
        env: the environment (unwrapped).
        window: where to draw.
        reader: the person's keys or gamepad (with the simulated pilot: keys for pause, restart, end).
        pilot: a `HumanPilot` (``shared`` exactly when ``controller`` is given) or a `SimulatedPilot`.
        controller: the policy; None: the pilot flies the whole row (a demonstration; the
            simulated pilot's is perturbed as in `pilot.shared_control.fly`).
        seed: seeds the env's reset.
        options: env reset options (`FlightConditions` fields).
        recorder: records the row as one episode (``meta``, extra column `REACTION_S`).
        meta: the episode's metadata (needed with ``recorder``).
        realtime: pace the ticks at the control rate (False: as fast as they step; tests).
        max_ticks: stop after this many ticks (outcome ``stopped``); None: no limit.
        before_frame: called with each frame's index (paused frames included) before it is read.

    Returns:
        ``row``, ``outcome`` (``complete``, ``collision``, ``timeout``, ``restarted``, ``quit``,
        ``stopped``), ``distance_m``, ``time_s`` (flight time), ``ticks``, ``pilot_ticks``,
        ``takeovers``, ``reactions_s``, ``reaction_mean_s``, ``realtime_factor`` (whole flight;
        None unpaced), ``frames``, ``paused_frames``, ``episode`` (its id, or None),
        ``takeover_records`` (`pilot.step.Takeover.as_dict` of each take-over and of a collision
        while the policy flew: time, place, the rules that held then, how long they had held,
        the hand-back), and ``log``: the flight as a `pilot.shared_control.FlightLog` (per-tick
        track, who flew, commands, each take-over with its frame), as a simulated flight gives it.
        Who flies is decided by `pilot.step.SharedControl`, the person's toggle (or the simulated
        pilot) deciding; ``reactions_s`` are the person's stick reactions after each take-over
        (`HumanPilot`), the records' ``reaction_s`` how long the rules had held before it.
    """
    human = pilot if isinstance(pilot, HumanPilot) else None
    if human is not None and human.shared != (controller is not None):
        raise OrchardNavError("fly_row: a HumanPilot is shared exactly when a controller flies")
    if recorder is not None and meta is None:
        raise OrchardNavError("fly_row: recording needs the episode's meta")
    control = SharedControl(None if human is not None else pilot, shared=controller is not None)
    obs, info = env.reset(seed=seed, options=options)
    sim = env.sim
    assert sim is not None
    control.reset()
    if human is not None:
        human.reset()
    if controller is not None:
        controller.reset()
    window.show_row(sim.spec, sim.lane)
    clock = TickClock(env.sim_config.ctrl_dt, realtime)
    episode = None
    if recorder is not None:
        columns = (REACTION_S, *ROW_COLUMNS)
        episode = recorder.begin_episode(meta, extra_columns=columns)  # type: ignore[arg-type]
    x_start = furthest = float(info["progress"])
    flying = controller is None
    command, stick = 0.0, math.nan
    ticks = pilot_ticks = frames = paused_frames = 0
    trail: list[tuple[float, float, bool]] = []
    xy: list[tuple[float, float]] = []
    flown_by: list[bool] = []
    flown: list[float] = []
    paused, outcome = False, ""
    alerts: list[str] = []
    last_draw = -math.inf

    def draw(banner: str = "") -> None:
        nonlocal last_draw
        who, detail, binding, help_line = _labels(human is None, controller is not None, flying, reader)
        n = control.takeovers
        status = [f"{env.conditions.preset} row {sim.lane}, {sim.spec.season}, {sim.spec.time_of_day}, "
                  f"{sim.spec.weather}",
                  f"t {sim.time:5.1f} s   {float(info['progress']) - x_start:5.1f} m   {sim.speed:g} m/s",
                  f"take-overs {n}" + (f"   mean reaction {human.mean_reaction_s:.2f} s"
                                      if human is not None and human.mean_reaction_s is not None else "")]
        state = sim.drone_state()
        window.draw(View(
            frame=obs[OBS_IMAGE], who=who, who_detail=detail, binding=binding, command=command,
            pose=(float(state.pos[0]), float(state.pos[1]), float(state.rpy[2])), trail=trail,
            stick=stick, max_yaw_rate_deg=env.sim_config.max_yaw_rate_deg,
            progress=(float(info["progress"]) - x_start, sim.end_x - x_start), status=status,
            realtime_factor=clock.factor, paused=paused, banner=banner, help=help_line, alerts=alerts,
        ))
        last_draw = time.monotonic()

    draw()
    clock.start()
    while True:
        if before_frame is not None:
            before_frame(frames)
        frames += 1
        inp = reader.poll()
        if getattr(reader, "connected", True) is False and not alerts:
            alerts.append("joystick disconnected: paused")
        if inp.quit or inp.restart:
            outcome = "quit" if inp.quit else "restarted"
            break
        if inp.pause:
            paused = not paused
            if paused:
                clock.pause()
            else:
                clock.resume()
        if paused:
            paused_frames += 1
            if human is not None and inp.takeover:  # taken over while paused: flies from the next tick
                human.update(PilotInput(takeover=True), sim.time)
                flying = human.in_control
            draw()
            clock.idle()
            continue
        t = float(info["time"])
        reaction = math.nan
        agent_cmd = None
        if controller is not None:  # the agent sees every tick, the pilot's too (a memory), as in `fly`
            agent_cmd = float(np.clip(controller.select_action(obs), -1.0, 1.0))
        if human is not None:  # the person's toggle decides; the rules are recorded all the same
            reaction = human.update(inp, t)
            stick = math.nan if human.in_control or controller is None else inp.yaw
            tick = control.step(sim, agent_cmd, row=row_state(info), person=human.in_control,
                                person_command=inp.yaw, frame=obs[OBS_IMAGE])
        else:  # the simulated pilot: a demonstration perturbed as in `fly`, or watching the policy
            tick = control.step(sim, agent_cmd, row=row_state(info), frame=obs[OBS_IMAGE])
        flying, command = tick.pilot, tick.command
        if not math.isfinite(command):
            raise OrchardNavError(f"the controller returned a non-finite command {command}")
        if recorder is not None:
            recorder.append(Tick(t, obs[OBS_IMAGE], obs[OBS_STATE], command, tick.who, tick.pilot_command),
                            extra={REACTION_S: reaction, **{c: float(info[c]) for c in ROW_COLUMNS}})
        if ticks % TRAIL_EVERY == 0:
            trail.append((float(sim.data.qpos[0]), float(sim.data.qpos[1]), flying))
        xy.append((float(sim.data.qpos[0]), float(sim.data.qpos[1])))
        flown_by.append(flying)
        flown.append(command)
        ticks += 1
        pilot_ticks += int(flying)
        obs, _, terminated, truncated, info = env.step(np.array([command], dtype=np.float32))
        clock.ticked()
        furthest = max(furthest, float(info["progress"]))
        if terminated or truncated:
            outcome = info.get("outcome", "timeout")
            break
        if max_ticks is not None and ticks >= max_ticks:
            outcome = "stopped"
            break
        if not clock.late() or time.monotonic() - last_draw >= MIN_DRAW_INTERVAL_S:
            draw()
        clock.wait()
    realtime_factor = clock.overall
    failures = control.finish(sim, row_state(info))  # with a collision while the agent flew
    takeovers = control.takeovers
    mean_reaction = human.mean_reaction_s if human is not None else None
    distance = furthest - x_start
    summary: dict[str, Any] = {
        "row": int(info["row"]), "outcome": outcome, "distance_m": round(distance, 3),
        "time_s": round(float(info["time"]), 3), "ticks": ticks, "pilot_ticks": pilot_ticks,
        "takeovers": takeovers, "reactions_s": [round(r, 3) for r in (human.reactions_s if human else [])],
        "reaction_mean_s": None if mean_reaction is None else round(mean_reaction, 3),
        "realtime_factor": None if realtime_factor is None else round(realtime_factor, 3),
        "frames": frames, "paused_frames": paused_frames, "episode": episode,
        "takeover_records": [f.as_dict() for f in failures],
        "log": FlightLog(np.array(xy, np.float64).reshape(-1, 2), np.array(flown_by, bool),
                         np.array(flown, np.float64), outcome, distance, float(info["time"]), takeovers,
                         int(info["row"]), [t.x_m for t in failures], failures),
    }
    if recorder is not None:
        recorder.end_episode(extra={k: summary[k] for k in ("outcome", "distance_m", "time_s", "takeovers",
                                                          "reaction_mean_s", "realtime_factor")})
    draw(outcome_banner(summary))
    return summary


def outcome_banner(summary: dict[str, Any]) -> str:
    """One line for the end of a row: its outcome and distance."""
    text = {"complete": "row complete", "collision": "collision", "timeout": "time limit",
            "restarted": "restarted", "quit": "ended", "stopped": "stopped"}.get(summary["outcome"],
                                                                               summary["outcome"])
    return f"{text}: {summary['distance_m']:.1f} m in {summary['time_s']:.1f} s"


def summary_line(summary: dict[str, Any]) -> str:
    """One line for the log at the end of a row."""
    reaction, factor = summary["reaction_mean_s"], summary["realtime_factor"]
    return (f"row {summary['row']}: {outcome_banner(summary)}, {summary['takeovers']} take-overs"
            + (f", mean reaction {reaction:.2f} s" if reaction is not None else "")
            + (f", real time {factor:.2f}×" if factor is not None else ""))


def hold(reader: InputReader, seconds: float, frame_dt: float = 1.0 / 30.0) -> bool:
    """Keep the last frame up for ``seconds`` (a key or button skips it); False when the person ends."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        inp = reader.poll()
        if inp.quit:
            return False
        if inp.restart or inp.takeover or inp.pause:
            return True
        time.sleep(frame_dt)
    return True


def make_reader(kind: str, ctrl_dt: float, gamepad_map: GamepadMap | None = None,
                joystick: Any = None) -> InputReader:
    """The input reader of pilot ``kind`` (`PILOT_KINDS`); a gamepad's joystick opened when not given."""
    if kind == "keyboard":
        return KeyboardReader(ctrl_dt)
    if kind == "sim":
        return KeyboardReader(ctrl_dt, steer=False)
    if kind == "gamepad":
        return GamepadReader(joystick if joystick is not None else open_joystick(),
                             gamepad_map or GamepadMap(), ctrl_dt)
    raise OrchardNavError(f"--pilot must be one of {list(PILOT_KINDS)}, got {kind!r}")


def fly_session(
    conditions: FlightConditions,
    sim_config: SimConfig,
    pilot_kind: str,
    controller: Controller | None = None,
    controller_name: str | None = None,
    checkpoint: str | None = None,
    record: Path | None = None,
    gamepad_map: GamepadMap | None = None,
    calibrate_to: Path | None = None,
    seed: int = 0,
    flights: int = 0,
    hold_s: float = 2.0,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Open the window and fly the row again and again (seeds ``seed``, ``seed + 1``, …) until the
    person ends (Esc) or ``flights`` rows are flown (0: no limit); the `fly_row` summaries.

    Args:
        conditions: where and how each row is flown.
        sim_config: the simulated drone and camera.
        pilot_kind: one of `PILOT_KINDS`.
        controller: the policy that flies when the pilot does not; None: the pilot demonstrates.
        controller_name: the policy's name in the recording (`EpisodeMeta.controller`).
        checkpoint: where the policy came from (`EpisodeMeta.checkpoint`).
        record: dataset folder, created or appended to (one episode a row); None: not recorded.
        gamepad_map: the joystick's map (``gamepad``; None: the defaults).
        calibrate_to: calibrate the joystick first and write its map here (``gamepad``).
        seed: seeds the first row's start and gusts (and the simulated pilot).
        flights: rows to fly; 0: until the person ends.
        hold_s: how long a row's outcome stays up before the next row, s.
        log: prints progress lines.
    """
    if pilot_kind not in PILOT_KINDS:
        raise OrchardNavError(f"--pilot must be one of {list(PILOT_KINDS)}, got {pilot_kind!r}")
    window = Window(f"orchardnav sim fly: {conditions.preset} row {conditions.row}")
    reader: Any = None
    joystick: Any = None
    env = recorder = None
    summaries: list[dict[str, Any]] = []
    try:
        joystick = open_joystick() if pilot_kind == "gamepad" else None
        if calibrate_to is not None:
            if joystick is None:
                raise OrchardNavError("--calibrate calibrates a gamepad; add --pilot gamepad")
            gamepad_map = calibrate(joystick, window, log)
            log(f"gamepad map written to {gamepad_map.save(calibrate_to)}")
        reader = make_reader(pilot_kind, sim_config.ctrl_dt, gamepad_map, joystick)
        recorder = Recorder(record) if record is not None else None
        env = OrchardRowEnv(sim_config=sim_config, conditions=conditions)
        k = 0
        while flights == 0 or k < flights:
            pilot: HumanPilot | SimulatedPilot = HumanPilot(shared=controller is not None)
            if pilot_kind == "sim":
                pilot = SimulatedPilot(PilotConfig(), seed=seed + k, ctrl_dt=sim_config.ctrl_dt)
            meta = None
            if recorder is not None:
                name = controller_name if controller is not None else DEMONSTRATOR.get(pilot_kind)
                meta = EpisodeMeta.simulated(
                    conditions, controller=name, checkpoint=checkpoint, seed=seed + k,
                    tags=("teleop", f"pilot:{pilot_kind}"),
                    config={"pilot": pilot_kind, "sim": to_dict(sim_config),
                            "gamepad_map": to_dict(gamepad_map) if pilot_kind == "gamepad" else None},
                )
            summary = fly_row(env, window, reader, pilot, controller, seed=seed + k, recorder=recorder,
                              meta=meta)
            summary.pop("log")  # the per-tick flight stays in the recording
            summaries.append(summary)
            log(summary_line(summary))
            k += 1
            if summary["outcome"] == "quit":
                break
            more = flights == 0 or k < flights
            if more and summary["outcome"] != "restarted" and not hold(reader, hold_s):
                break
    finally:
        if recorder is not None:
            recorder.close()
        if env is not None:
            env.close()
        if reader is not None:
            reader.close()
        if pilot_kind == "gamepad":
            window.pg.joystick.quit()
        window.close()
    return summaries
