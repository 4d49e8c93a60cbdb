"""Shared control of one flight: the agent flies, the simulated pilot watches and takes over.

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
from orchardnav.keys import AGENT, OBS_IMAGE, OBS_STATE, PILOT
from orchardnav.pilot.expert import Expert, ExpertConfig
from orchardnav.pilot.intervention import RULE_COLLISION, InterventionConfig, WatchingPilot, unsafe_reasons
from orchardnav.sim import constants as C
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.sim.flight import OrchardSim
from orchardnav.sim.geometry import RowState, corridor_bounds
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

    def reset(self) -> None:
        """A new flight."""
        self.expert.reset()
        self.watch.reset()
        self._noise = 0.0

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
        return max(-1.0, min(1.0, a + self.watch.stick_noise()))

    def wants_control(self, info: dict[str, Any], speed: float, alerted: bool = False) -> bool:
        """Watch one tick (``info`` from the env); True while the pilot flies. ``alerted``: a
        risk monitor has alerted the pilot (`WatchingPilot.update`)."""
        return self.watch.update(row_state(info), speed, alerted)


def row_state(info: dict[str, Any]) -> RowState:
    """The `RowState` in an env's ``info`` dict."""
    return RowState(**{k: info[k] for k in RowState.__dataclass_fields__})


@dataclass(frozen=True)
class Takeover:
    """One failure of the agent: a take-over by the pilot, or a collision while the agent flew."""

    tick: int
    """Index in the flight's per-tick arrays of the first pilot tick (a collision: the last tick)."""
    x_m: float
    """Progress along the row from the flight's start, m (as in `FlightLog.failure_distances`)."""
    rules: tuple[str, ...]
    """Why: the take-over rules that held (``intervention.RULES``), or ``(RULE_COLLISION,)``."""
    frame: np.ndarray
    """(H, W, 3) uint8 RGB camera frame of that tick (a copy)."""
    reaction_s: float = math.nan
    """How long the rules had held when the pilot took over, s (NaN for a collision)."""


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
    hold = max(1, round(alert_hold_s / pilot.ctrl_dt)) if alert is not None and pilot is not None else 0
    alerted_for, alarming, alarms = 0, False, 0
    obs, info = env.reset(seed=seed, options=options)
    if pilot is not None:
        pilot.reset()
    if agent is not None:
        agent.reset()
    speed = env.sim.speed  # type: ignore[union-attr]
    xy, flown, commands, fail = [], [], [], []
    takeovers: list[Takeover] = []
    reasons: tuple[str, ...] = ()  # the rules that held on the last agent tick on which any held
    interventions, pilot_flying = 0, agent is None
    x_start = furthest = float(info["progress"])
    while True:
        pilot_cmd = pilot.command(env.sim) if pilot is not None else math.nan  # type: ignore[arg-type]
        if agent is not None and pilot is not None:
            was = pilot_flying
            # the monitor watches every tick (its score may carry a history), but alarms only
            # while the agent flies
            on = bool(alert(obs)) if alert is not None else False
            if not was:  # the pilot takes over on a tick the rules hold; keep the last ones that did
                reasons = unsafe_reasons(row_state(info), speed, pilot.watch.thresholds()) or reasons
                if alert is not None:
                    alarms += on and not alarming
                    alarming = on
                    alerted_for = hold if on else max(0, alerted_for - 1)
            pilot_flying = pilot.wants_control(info, speed, alerted_for > 0)
            if pilot_flying and not was:
                interventions += 1
                fail.append(float(info["progress"]) - x_start)
                takeovers.append(Takeover(len(xy), fail[-1], reasons, np.array(obs[OBS_IMAGE], copy=True),
                                          pilot.watch.reaction_s))
                reasons, alerted_for, alarming = (), 0, False
        if agent is None:  # a demonstration: the pilot's command, perturbed
            cmd = max(-1.0, min(1.0, pilot_cmd + pilot.demo_perturbation(env.sim)))  # type: ignore[union-attr,arg-type]
        else:  # the agent sees every tick, the pilot's too (a memory, as onboard), flies its own
            agent_cmd = float(np.clip(agent.select_action(obs), -1.0, 1.0))
            if not math.isfinite(agent_cmd):
                raise ValueError(f"controller returned a non-finite command {agent_cmd}")
            cmd = pilot_cmd if pilot_flying else agent_cmd
        if not math.isfinite(cmd):
            raise ValueError(f"controller returned a non-finite command {cmd}")
        if on_tick is not None:
            on_tick(Tick(float(info["time"]), obs[OBS_IMAGE], obs[OBS_STATE], cmd,
                         PILOT if pilot_flying else AGENT, pilot_cmd))
        xy.append((float(env.sim.data.qpos[0]), float(env.sim.data.qpos[1])))  # type: ignore[union-attr]
        flown.append(pilot_flying)
        commands.append(cmd)
        image = obs[OBS_IMAGE]  # this tick's frame (the env renders a new array every step)
        obs, _, terminated, truncated, info = env.step(np.array([cmd], dtype=np.float32))
        furthest = max(furthest, float(info["progress"]))
        if terminated or truncated:
            break
    outcome = info.get("outcome", "timeout")
    if outcome == "collision" and not pilot_flying:
        fail.append(float(info["progress"]) - x_start)  # a collision while the agent flew
        takeovers.append(Takeover(len(xy) - 1, fail[-1], (RULE_COLLISION,), np.array(image, copy=True)))
    return FlightLog(
        np.array(xy).reshape(-1, 2),
        np.array(flown, dtype=bool),
        np.array(commands),
        outcome,
        furthest - x_start,
        float(info["time"]),
        interventions,
        int(info["row"]),
        fail,
        takeovers,
        alarms,
    )
