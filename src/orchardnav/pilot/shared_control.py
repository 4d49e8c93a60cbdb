"""The simulated pilot, and one row flown under shared control: the agent flies, the pilot
watches and takes over (who flies each tick is decided by `pilot.step.SharedControl`).

This is the roll-out of intervention-based imitation learning (paper, Algorithm 1): every
tick is labelled with who flew it; the pilot's command is known on every tick (the expert
is queried even while the agent flies), but only pilot-flown ticks become demonstrations.
The agent is queried on every tick too, the pilot's included, as onboard (`deploy.onboard`):
a controller with a memory remembers the whole flight, not only its own stretches.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orchardnav.controller import Controller
from orchardnav.keys import MAX_YAW_RATE_DEG, OBS_IMAGE, OBS_STATE
from orchardnav.pilot.expert import Expert, ExpertConfig
from orchardnav.pilot.intervention import InterventionConfig, WatchingPilot
from orchardnav.pilot.step import SharedControl, Takeover
from orchardnav.sim import constants as C
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.sim.flight import OrchardSim
from orchardnav.sim.geometry import (
    PATH_HORIZON_S,
    RowState,
    corridor_bounds,
    path_clearance,
    predicted_path,
    wrap_angle,
)
from orchardnav.tick import Tick


@dataclass(frozen=True)
class DemoNoiseConfig:
    """Perturbation of the pilot's demonstration flights (DART; Laskey et al., 2017).

    A pilot who flies perfectly down the centre shows the learner nothing about coming back
    from a drift: every frame looks alike and the command is ≈ 0. While the pilot flies a
    whole demonstration row, an Ornstein–Uhlenbeck process is added to the command that flies
    (``command``); the pilot's own command, which corrects the drift it causes, is recorded as
    ``pilot_command`` and is the label to learn. Shared-control flights are not perturbed.
    """

    std: float = 0.3
    """Stationary standard deviation, command units (0.3 ≈ 13.5 °/s); 0 turns it off."""
    tau_s: float = 1.0
    """Correlation time, s."""
    open_width: float = 1.8
    """Free width for the hull's centre ahead (`free_width_ahead`) at and above which the
    perturbation is applied in full, m. The mixed orchard's lanes (seed 0) stay this wide but
    for one spot of 1.77 m (summer, row 1, 5 m in)."""
    closed_width: float = 0.9
    """…and at and below which it is off, m (linear in between): a perturbation that drives the
    pilot into a tree leaves no recovery to learn from (``docs/dagger.md``)."""
    lookahead: float = 6.0
    """How far ahead the free width is measured, m (≈ 10 s at 0.6 m/s)."""

    def __post_init__(self) -> None:
        if self.std < 0 or self.tau_s <= 0:
            raise ValueError(f"demo noise needs std ≥ 0 and tau_s > 0, got {self}")
        if not 0 <= self.closed_width < self.open_width or self.lookahead < 0:
            raise ValueError(f"demo noise needs 0 ≤ closed_width < open_width and lookahead ≥ 0, got {self}")


def free_width_ahead(
    circles: np.ndarray, x: float, lane_y: float, half_width: float, ahead: float, step: float = 0.25
) -> float:
    """Narrowest free interval for the hull's centre from 0.5 m behind ``x`` to ``ahead`` m in front, m.

    Args:
        circles: (M, 4) obstacle circles at the drone's height (``ObstacleField.near``).
        x: the drone's world x, m.  lane_y: the lane's centre line, world y, m.
        half_width: half the row spacing, m.
    """
    width = math.inf
    for d in np.arange(-0.5, ahead + 1e-9, step):
        right, left = corridor_bounds(circles, x + float(d), lane_y, half_width, C.COLLISION_RADIUS)
        width = min(width, left - right)
    return width


@dataclass(frozen=True)
class PilotConfig:
    """The simulated pilot: how it steers and when it steps in."""

    expert: ExpertConfig = field(default_factory=ExpertConfig)
    """Steering."""
    intervention: InterventionConfig = field(default_factory=InterventionConfig)
    """Take-over and hand-back."""
    demo_noise: DemoNoiseConfig = field(default_factory=DemoNoiseConfig)
    """Perturbation of demonstration flights (the pilot alone)."""
    avoid_clearance: float = 0.15
    """A person does not steer into a tree they see coming: when the path the pilot's command
    would fly over `sim.geometry.PATH_HORIZON_S` comes nearer an obstacle than this, m, the pilot
    takes the command nearest its own whose path keeps this clearance (or, if none does, the
    one that keeps the most), leaving out those that turn a nose already off the lane further
    away, past ±90° of the lane's direction at the horizon (`AVOID_MAX_HEADING`). 0 … −inf: the
    expert's command as it is."""
    brake_speed: float | None = 0.2
    """The flying pilot slows the drone as the path it steers comes near a tree, as a person at
    the sticks pulls back: to this forward speed, m/s, at `avoid_clearance` or nearer (at
    0.8–1.0 m/s a pilot that only steered let the drone hit trees, ``docs/dagger.md``); None: it
    only steers, at the flight's speed."""
    slow_gain: float = 2.0
    """Each metre of the path's clearance above `avoid_clearance` allows this much more forward
    speed above `brake_speed`, (m/s)/m: at 1 m/s the pilot slows within 0.55 m of a tree, at
    0.6 m/s within 0.35 m."""

    def __post_init__(self) -> None:
        if not self.avoid_clearance < 1.0:
            raise ValueError(f"avoid_clearance must be < 1 m, got {self.avoid_clearance}")
        if self.brake_speed is not None and not self.brake_speed >= 0:
            raise ValueError(f"brake_speed must be ≥ 0 m/s or None, got {self.brake_speed}")
        if not self.slow_gain >= 0:
            raise ValueError(f"slow_gain must be ≥ 0 (m/s)/m, got {self.slow_gain}")


AVOID_COMMANDS = tuple(float(c) for c in np.linspace(-1.0, 1.0, 9))
"""The commands a pilot steering clear of a tree picks among."""
AVOID_MAX_HEADING = math.pi / 2
"""A pilot flying down a lane does not turn the drone across or back along it to dodge a tree:
a command is a way out only if the nose is then within this of the lane's direction, rad. (The
predicted path of a hard turn curls up on itself and looks clear of a tree the drone, its
velocity lagging its nose, then flies into: at 1 m/s, 58° off the lane with a tree 1.4 m
ahead, a spin away from the lane hit it where the turn back along the lane passed it.)"""


AVOID_OFF_LANE = math.radians(30.0)
"""How far off the lane's direction the nose must already be, rad, before a turn further away is
no way out (`AVOID_MAX_HEADING`): from a nose along the lane, a full turn away is the dodge."""


def _across_the_lane(heading: float, yaw_rate: float) -> bool:
    """Whether turning at ``yaw_rate`` (rad/s) from ``heading`` (rad, from the lane's direction)
    turns a nose already `AVOID_OFF_LANE` off it further away, past `AVOID_MAX_HEADING` at the
    horizon."""
    further = yaw_rate * heading > 0 and abs(heading) > AVOID_OFF_LANE
    return further and abs(wrap_angle(heading + yaw_rate * PATH_HORIZON_S)) > AVOID_MAX_HEADING


class SimulatedPilot:
    """Expert steering plus the take-over model, over a running `OrchardRowEnv`.

    Args:
        cfg: pilot settings.
        seed: seeds the pilot's delays, stick noise and demonstration perturbation.
        ctrl_dt: control period, s.
    """

    def __init__(self, cfg: PilotConfig | None = None, seed: int = 0, ctrl_dt: float = 1.0 / 30.0) -> None:
        self.cfg = cfg or PilotConfig()
        self.ctrl_dt = ctrl_dt
        self.expert = Expert(self.cfg.expert, ctrl_dt)
        self.watch = WatchingPilot(self.cfg.intervention, np.random.default_rng(seed), ctrl_dt)
        self._noise_rng = np.random.default_rng([seed, 1])
        self._noise = 0.0
        self.clearance = math.inf
        """How near a tree the path of the last `command` comes, m (`sim.geometry.path_clearance`);
        a flying pilot slows the drone as it shrinks (`speed_limit`)."""

    def reset(self) -> None:
        """A new flight."""
        self.expert.reset()
        self.watch.reset()
        self._noise = 0.0
        self.clearance = math.inf

    def demo_perturbation(self, sim: OrchardSim) -> float:
        """This tick's perturbation of a demonstration flight, command units (see `DemoNoiseConfig`).

        The process runs on every tick; where the lane ahead narrows it is faded out.
        """
        cfg = self.cfg.demo_noise
        if cfg.std == 0:
            return 0.0
        a = self.ctrl_dt / cfg.tau_s
        kick = cfg.std * math.sqrt(2.0 * a) * float(self._noise_rng.standard_normal())
        self._noise += -a * self._noise + kick
        view = sim.lane_view(ahead=cfg.lookahead + 2.0)  # the lane as if flown towards +x
        width = free_width_ahead(view.circles, float(view.pos[0]), sim.lane_y, sim.spec.row_spacing / 2,
                                 cfg.lookahead)
        fade = (width - cfg.closed_width) / (cfg.open_width - cfg.closed_width)
        return self._noise * min(1.0, max(0.0, fade))

    def speed_limit(self) -> float | None:
        """The forward speed the pilot allows itself on the path of its last `command`, m/s:
        ``brake_speed + slow_gain·(clearance − avoid_clearance)``, at least ``brake_speed``
        (`PilotConfig`); None: it only steers."""
        cfg = self.cfg
        if cfg.brake_speed is None:
            return None
        return cfg.brake_speed + cfg.slow_gain * max(0.0, self.clearance - cfg.avoid_clearance)

    def command(self, sim: OrchardSim) -> float:
        """The pilot's command this tick, in [-1, 1] (expert plus stick noise), in whichever
        direction the lane is flown (`OrchardSim.lane_view`)."""
        v = sim.lane_view()  # the lane as if flown towards +x: the expert's frame
        a = self.expert.act(
            v.pos,
            v.vel_world,
            v.yaw,
            v.circles,
            sim.lane_y,
            sim.spec.row_spacing / 2,
            C.COLLISION_RADIUS,
        )
        a = max(-1.0, min(1.0, a + self.watch.stick_noise()))
        return self._clear_of_trees(a, v)

    def _clear_of_trees(self, command: float, v: Any) -> float:
        """``command``, or the nearest of `AVOID_COMMANDS` whose predicted path stays clear
        (`PilotConfig.avoid_clearance`), in the lane's frame ``v``; sets `clearance`."""
        margin = self.cfg.avoid_clearance
        self.clearance = math.inf
        if not margin > 0 or not len(v.circles):
            return command
        rate = math.radians(MAX_YAW_RATE_DEG)

        def clear(c: float) -> float:
            return path_clearance(v.circles, predicted_path(v.pos, v.vel_world, c * rate))

        self.clearance = clear(command)
        if self.clearance >= margin:
            return command
        heading = float(v.yaw)
        ways_out = [c for c in AVOID_COMMANDS if not _across_the_lane(heading, c * rate)]
        if not ways_out:  # already further off the lane than that: the turn back is the way out
            return command
        scored = [(clear(c), c) for c in ways_out]
        safe = [(d, c) for d, c in scored if d >= margin]
        self.clearance, chosen = min(safe, key=lambda dc: abs(dc[1] - command)) if safe else max(scored)
        return chosen

    def wants_control(self, info: dict[str, Any], speed: float, alerted: bool = False) -> bool:
        """Watch one tick (``info`` from the env); True while the pilot flies. ``alerted``: a
        risk monitor has alerted the pilot (`WatchingPilot.update`)."""
        return self.watch.update(row_state(info), speed, alerted)


def row_state(info: dict[str, Any]) -> RowState:
    """The `RowState` in an env's ``info`` dict."""
    return RowState(**{k: info[k] for k in RowState.__dataclass_fields__})


@dataclass
class FlightLog:
    """What happened in one flight (per-tick arrays of equal length N).

    Attributes:
        xy_world: (N, 2) positions, world ENU, m.  pilot: (N,) True where the pilot flew.
        commands: (N,) commands that flew.  outcome: ``complete``, ``collision`` or ``timeout``.
        distance: how far along the row the flight got, m: its furthest point from the start
            (a drone that turns back has failed where it turned).  time: flight time, s.
        interventions: number of take-overs.  row: flight row.
    """

    xy_world: np.ndarray
    pilot: np.ndarray
    commands: np.ndarray
    outcome: str
    distance: float
    time: float
    interventions: int
    row: int
    failure_distances: list[float] = field(default_factory=list)
    """Distance along the row at each take-over (a failure of the agent), m."""
    takeovers: list[Takeover] = field(default_factory=list)
    """Each failure with its tick, reasons and camera frame, in flight order (as ``failure_distances``)."""
    alarms: int = 0
    """Times a risk monitor alerted the pilot (``alert`` of `fly`)."""

    @property
    def ticks(self) -> int:
        return len(self.pilot)

    @property
    def pilot_ticks(self) -> int:
        return int(np.sum(self.pilot))

    def summary(self) -> dict[str, Any]:
        """Plain numbers for JSON."""
        return {
            "row": self.row,
            "outcome": self.outcome,
            "distance_m": round(self.distance, 3),
            "time_s": round(self.time, 3),
            "ticks": self.ticks,
            "pilot_ticks": self.pilot_ticks,
            "interventions": self.interventions,
            "failure_distances_m": [round(d, 3) for d in self.failure_distances],
        }


TickSink = Callable[[Tick], None]
"""Receives each tick before it is flown (``iteration`` left None: the episode's)."""


def fly_expert(sim: OrchardSim, pilot: SimulatedPilot, lane: int, rng: np.random.Generator) -> FlightLog:
    """The pilot alone flies row ``lane`` of ``sim`` without rendering (for checks and maps)."""
    sim.reset(lane, rng)
    pilot.reset()
    xy, commands = [], []
    while not sim.collided and sim.time < sim.max_time and sim.data.qpos[0] <= sim.end_x:
        xy.append((float(sim.data.qpos[0]), float(sim.data.qpos[1])))
        commands.append(pilot.command(sim))
        sim.step(commands[-1])
    outcome = "collision" if sim.collided else ("complete" if sim.data.qpos[0] > sim.end_x else "timeout")
    n = len(xy)
    return FlightLog(
        np.array(xy).reshape(n, 2),
        np.ones(n, dtype=bool),
        np.array(commands),
        outcome,
        float(sim.data.qpos[0]) - C.START_X,
        sim.time,
        0,
        lane,
    )


def fly(
    env: OrchardRowEnv,
    agent: Controller | None,
    pilot: SimulatedPilot | None,
    seed: int,
    options: dict[str, Any] | None = None,
    on_tick: TickSink | None = None,
    alert: Callable[[dict[str, np.ndarray]], bool] | None = None,
    alert_hold_s: float = 2.0,
) -> FlightLog:
    """Fly one row: under shared control, by the pilot alone, or by the agent alone.

    Args:
        env: the environment (unwrapped).
        agent: the learned controller; None: the pilot flies the whole row (a demonstration,
            perturbed by ``pilot.cfg.demo_noise``; ``pilot_command`` records the pilot's own).
        pilot: the simulated pilot; None: the agent flies with nobody watching (no pilot
            command is known, ``pilot_command`` is NaN).
        seed: seeds the env's reset.
        options: env reset options: `FlightConditions` fields (preset, row, season, …).
        on_tick: called with every tick before it is flown (e.g. a dataset recorder).
        alert: under shared control, a risk monitor's alarm: called with every observation
            (the pilot's ticks too, so a score's history is the whole flight's); True on a
            tick the agent flies alerts the pilot, who stays alerted ``alert_hold_s`` s
            after the last alarm and meanwhile reacts sooner (`WatchingPilot.update`).
        alert_hold_s: how long an alarm keeps the pilot alerted, s.
    """
    if agent is None and pilot is None:
        raise ValueError("fly() needs an agent, a pilot, or both")
    control = SharedControl(pilot, shared=agent is not None, alert_hold_s=alert_hold_s)
    obs, info = env.reset(seed=seed, options=options)
    control.reset()
    if agent is not None:
        agent.reset()
    sim = env.sim
    assert sim is not None
    watched = agent is not None and pilot is not None
    xy, flown, commands = [], [], []
    x_start = furthest = float(info["progress"])
    while True:
        # the monitor scores every tick (its score may carry a history); it alarms while the agent flies
        alarm = bool(alert(obs)) if alert is not None and watched else False
        agent_cmd = None
        if agent is not None:  # the agent sees every tick, the pilot's too (a memory, as onboard)
            agent_cmd = float(np.clip(agent.select_action(obs), -1.0, 1.0))
            if not math.isfinite(agent_cmd):
                raise ValueError(f"controller returned a non-finite command {agent_cmd}")
        tick = control.step(sim, agent_cmd, row=row_state(info), alarm=alarm, frame=obs[OBS_IMAGE])
        if not math.isfinite(tick.command):
            raise ValueError(f"controller returned a non-finite command {tick.command}")
        if on_tick is not None:
            on_tick(Tick(float(info["time"]), obs[OBS_IMAGE], obs[OBS_STATE], tick.command, tick.who,
                         tick.pilot_command))
        xy.append((float(sim.data.qpos[0]), float(sim.data.qpos[1])))
        flown.append(tick.pilot)
        commands.append(tick.command)
        obs, _, terminated, truncated, info = env.step(np.array([tick.command], dtype=np.float32))
        furthest = max(furthest, float(info["progress"]))
        if terminated or truncated:
            break
    takeovers = control.finish(sim, row_state(info))
    outcome = info.get("outcome", "timeout")
    return FlightLog(
        np.array(xy).reshape(-1, 2),
        np.array(flown, dtype=bool),
        np.array(commands),
        outcome,
        furthest - x_start,
        float(info["time"]),
        control.takeovers,
        int(info["row"]),
        [t.x_m for t in takeovers],
        takeovers,
        control.alarms,
    )
