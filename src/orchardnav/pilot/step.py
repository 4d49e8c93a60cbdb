"""One tick of shared control: who flies, the command that flies, and the record of each take-over.

Every flight a pilot watches decides who flies here, one control tick at a time: the simulated
loop (`pilot.shared_control.fly`), a row in the window (`teleop.session.fly_row`), a block
mission's lanes (`mission.block`) and the simulated PX4 vehicle (`deploy.vehicle.SimVehicle`,
which then acts by mode switches). So a take-over means the same thing in each, and is recorded
the same way (`Takeover`).

Who decides:

* the **simulated pilot** (`pilot.shared_control.SimulatedPilot`): its take-over model
  (`intervention.WatchingPilot.update`) watches the true row state; its command (the expert's
  plus stick noise) is computed on every tick, the agent's ticks too, so its streams do not
  depend on who flew;
* a **person**: the caller says each tick whether they want control (their toggle, a switch) and
  what their stick says. The take-over rules are still evaluated, on the thresholds of
  ``rules``, so a person's take-over records which rules a simulated pilot would have seen hold
  at that moment (possibly none) and for how long.

Frames: positions are world ENU, m; ``x_m`` is progress along the row (`RowState.progress`, in
the lane's flying direction) from the first tick after `SharedControl.reset`; times are the
simulator's flight time (`OrchardSim.time`), s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from orchardnav.keys import AGENT, PILOT
from orchardnav.pilot.intervention import RULE_COLLISION, InterventionConfig, WatchingPilot, unsafe_reasons
from orchardnav.sim.flight import OrchardSim
from orchardnav.sim.geometry import RowState

NO_FRAME = np.zeros((0, 0, 3), np.uint8)
"""The frame of a record whose caller renders no camera (the simulated vehicle)."""


class WatchfulPilot(Protocol):
    """What the step needs of a simulated pilot (`pilot.shared_control.SimulatedPilot`)."""

    watch: WatchingPilot
    """The take-over and hand-back model."""

    def reset(self) -> None:
        """A new flight."""

    def command(self, sim: OrchardSim) -> float:
        """The pilot's command this tick, in [-1, 1]."""
        ...

    def demo_perturbation(self, sim: OrchardSim) -> float:
        """This tick's perturbation of a demonstration, command units."""
        ...

    def speed_limit(self) -> float | None:
        """The forward speed the pilot slows the drone to while it flies, m/s, after its last
        `command`; None: the flight's."""
        ...


@dataclass(frozen=True)
class Takeover:
    """One failure of the agent: a take-over by the pilot, or a collision while the agent flew."""

    tick: int
    """Index of the first pilot tick among the steps since the `SharedControl` was made (a
    collision: its last tick); in a one-row flight, the index in its per-tick arrays."""
    x_m: float
    """Progress along the row from the flight's start, m (as in `FlightLog.failure_distances`;
    a collision: after the last tick)."""
    rules: tuple[str, ...]
    """The take-over rules (``intervention.RULES``) that held on that tick, or
    ``(RULE_COLLISION,)``; a person may take over when none holds: ``()``."""
    frame: np.ndarray
    """(H, W, 3) uint8 RGB camera frame of that tick (a copy); `NO_FRAME` when none was given."""
    reaction_s: float = math.nan
    """How long the rules had held when the pilot took over, s (the simulated pilot's delay; a
    person's, measured the same way); NaN for a collision or when no rule held."""
    time_s: float = math.nan
    """Flight time of the take-over tick, s (a collision: after the last tick)."""
    xy_world: tuple[float, float] = (math.nan, math.nan)
    """Where: x, y in world ENU, m, on that tick."""
    handback_s: float = math.nan
    """Flight time of the first tick the agent flew again, s; NaN: the pilot flew to the end of
    the flight (or of the stretch, see `SharedControl.reset`), and for a collision."""

    @property
    def collision(self) -> bool:
        """A collision while the agent flew, not a take-over."""
        return self.rules == (RULE_COLLISION,)

    def as_dict(self) -> dict[str, Any]:
        """Plain values for JSON (no frame; NaN as None; m, s)."""

        def num(v: float, nd: int = 4) -> float | None:
            return None if math.isnan(v) else round(float(v), nd)

        return {"tick": self.tick, "time_s": num(self.time_s), "x_m": num(self.x_m),
                "xy_world": [num(self.xy_world[0]), num(self.xy_world[1])], "rules": list(self.rules),
                "reaction_s": num(self.reaction_s), "handback_s": num(self.handback_s)}


@dataclass(frozen=True)
class Control:
    """What `SharedControl.step` decided for one tick."""

    pilot: bool
    """The pilot flies this tick (else the agent)."""
    command: float
    """The command that flies, in [-1, 1] (× max yaw rate; + turns left); NaN when the agent flies
    and its command was not given (a caller that flies the agent's side itself)."""
    pilot_command: float
    """The pilot's own command this tick (a demonstration's unperturbed one); NaN when not known
    (nobody watches; a person who is not flying)."""
    takeover: bool = False
    """The pilot took over on this tick."""
    handback: bool = False
    """The pilot handed back on this tick."""

    @property
    def who(self) -> str:
        """`keys.PILOT` or `keys.AGENT`: the tick's ``controlled_by`` label."""
        return PILOT if self.pilot else AGENT


class SharedControl:
    """Who flies each tick of a flight, and the record of each take-over.

    Use: `reset` at the start of a flight (or of a stretch the pilot watches afresh, such as a
    new lane), `step` once per control tick before it is flown, `finish` at the end.

    Args:
        pilot: the simulated pilot; None: a person decides (``person`` of `step`), or, given no
            person either, the agent flies with nobody watching.
        shared: an agent flies when the pilot does not; False: a demonstration, the pilot flies
            every tick (the simulated pilot's command perturbed by its ``demo_noise``).
        rules: the take-over thresholds evaluated for a person's records; None: the defaults.
            A simulated pilot's records use its own thresholds in force (drift included).
        alert_hold_s: how long a risk monitor's alarm keeps the pilot alerted, s (`step`'s
            ``alarm``; `intervention.WatchingPilot.update`'s ``alerted``).
    """

    def __init__(self, pilot: WatchfulPilot | None = None, *, shared: bool = True,
                 rules: InterventionConfig | None = None, alert_hold_s: float = 2.0) -> None:
        if alert_hold_s < 0:
            raise ValueError(f"alert_hold_s must be ≥ 0, got {alert_hold_s}")
        self.pilot = pilot
        self.shared = shared
        self.rules = rules or InterventionConfig()
        self.alert_hold_s = alert_hold_s
        self.alarms = 0
        """Times a risk monitor alerted the pilot (rising edges of ``alarm`` while the agent flew)."""
        self.handbacks = 0
        """Hand-backs so far."""
        self._records: list[Takeover] = []
        self._open: int | None = None  # index of the take-over not yet handed back
        self._ticks = 0
        self._start()

    # -- state ---------------------------------------------------------------------------------

    def reset(self) -> None:
        """A new flight or stretch: the agent flies (a demonstration: the pilot), the simulated
        pilot starts afresh, progress is counted from the next tick. Records are kept; a take-over
        still open stays without a hand-back."""
        if self.pilot is not None:
            self.pilot.reset()
        self._start()

    def _start(self) -> None:
        self._open = None
        self.flying = not self.shared
        """The pilot is in control (after the last `step`)."""
        self._x_start: float | None = None
        self._unsafe_ticks = 0  # ticks the rules have held in a row while the agent flew
        self._alerted_for = 0  # ticks the pilot stays alerted
        self._alarming = False
        self._frame: np.ndarray | None = None
        self._collided = False

    @property
    def takeovers(self) -> int:
        """Take-overs so far (collisions not counted)."""
        return sum(not t.collision for t in self._records)

    def thresholds(self) -> InterventionConfig:
        """The take-over thresholds the records are evaluated on this tick."""
        return self.pilot.watch.thresholds() if self.pilot is not None else self.rules

    # -- one tick ------------------------------------------------------------------------------

    def step(self, sim: OrchardSim, agent_command: float | None = None, *, row: RowState | None = None,
             person: bool | None = None, person_command: float = math.nan, alarm: bool = False,
             frame: np.ndarray | None = None, can_hand_back: bool = True) -> Control:
        """Decide one control tick, before it is flown.

        Args:
            sim: the simulator, in the state the tick starts from (true state, lane, speed, time).
            agent_command: the agent's command this tick, in [-1, 1]; None: the caller flies the
                agent's side itself (a planner, an offboard computer).
            row: ``sim.row_state()`` when the caller has it already.
            person: a person decides: True while they want control (their toggle or switch);
                None: the simulated pilot decides.
            person_command: the person's stick, in [-1, 1] (+ left), with ``person``.
            alarm: a risk monitor alarms this tick (counted and alerting only while the agent flies).
            frame: (H, W, 3) uint8 camera frame of this tick, kept (copied) in a take-over's record.
            can_hand_back: False while the agent cannot take the drone back (no offboard
                setpoints): a flying pilot keeps it and the hand-back decision waits.

        Returns:
            Who flies, the command that flies and whether control changed hands.
        """
        if person is not None and self.pilot is not None:
            raise ValueError("a flight has one pilot: a person (person=...) or the simulated pilot, not both")
        if not self.shared and self.pilot is None and person is None:
            raise ValueError("a demonstration needs the simulated pilot or a person")
        row = row if row is not None else sim.row_state()
        if self._x_start is None:
            self._x_start = row.progress
        self._frame = frame
        pilot_cmd = self.pilot.command(sim) if self.pilot is not None else math.nan
        was = self.flying
        if not self.shared:  # a demonstration: the pilot flies every tick
            if person is not None or self.pilot is None:
                command = pilot_cmd = float(person_command)
            else:
                command = max(-1.0, min(1.0, pilot_cmd + self.pilot.demo_perturbation(sim)))
            self._slow(sim, True)
            self._ticks += 1
            return Control(True, command, pilot_cmd)
        wants = self._decide(row, sim.speed, sim.cfg.ctrl_dt, was, person, alarm, can_hand_back)
        takeover, handback = wants and not was, was and not wants
        if takeover:
            reasons = unsafe_reasons(row, sim.speed, self.thresholds())
            reaction = self._unsafe_ticks * sim.cfg.ctrl_dt if reasons else math.nan
            pos = sim.data.qpos
            self._open = len(self._records)
            self._records.append(Takeover(
                self._ticks, row.progress - self._x_start, reasons, _copy(frame), reaction, float(sim.time),
                (float(pos[0]), float(pos[1]))))
            self._unsafe_ticks, self._alerted_for, self._alarming = 0, 0, False
        if handback:
            self.handbacks += 1
            if self._open is not None:
                self._records[self._open] = replace(self._records[self._open], handback_s=float(sim.time))
                self._open = None
        self.flying = wants
        self._slow(sim, wants)
        if person is not None:
            pilot_cmd = float(person_command) if wants else math.nan
        agent = math.nan if agent_command is None else float(agent_command)
        self._ticks += 1
        return Control(wants, pilot_cmd if wants else agent, pilot_cmd, takeover, handback)

    def _slow(self, sim: OrchardSim, pilot_flies: bool) -> None:
        """A flying simulated pilot's speed limit this tick (`OrchardSim.slow_to`); otherwise the
        flight's speed flies."""
        sim.slow_to = self.pilot.speed_limit() if self.pilot is not None and pilot_flies else None

    def _decide(self, row: RowState, speed: float, dt: float, was: bool, person: bool | None, alarm: bool,
                can_hand_back: bool) -> bool:
        """Whether the pilot is in control this tick (a take-over counts the rules' hold first)."""
        if not was:  # the monitor alarms only while the agent flies
            self.alarms += alarm and not self._alarming
            self._alarming = alarm
            hold = max(1, round(self.alert_hold_s / dt))
            self._alerted_for = hold if alarm else max(0, self._alerted_for - 1)
        if was and not can_hand_back:
            wants = True
        elif person is not None:
            wants = bool(person)
        elif self.pilot is not None:
            wants = self.pilot.watch.update(row, speed, self._alerted_for > 0)
        else:  # nobody watches
            wants = False
        if not was:  # how long the rules have held, on the thresholds in force this tick
            held = bool(unsafe_reasons(row, speed, self.thresholds()))
            self._unsafe_ticks = self._unsafe_ticks + 1 if held else 0
        return wants

    # -- the end -------------------------------------------------------------------------------

    def finish(self, sim: OrchardSim | None = None, row: RowState | None = None) -> list[Takeover]:
        """The flight's records so far, in flight order.

        Args:
            sim: the simulator after the flight's last tick: when it has collided while the agent
                flew that tick, a collision record is added (once), where the drone is now.
            row: ``sim.row_state()`` when the caller has it already.
        """
        if sim is not None and sim.collided and not self.flying and self._x_start is not None \
                and not self._collided:
            self._collided = True
            row = row if row is not None else sim.row_state()
            pos = sim.data.qpos
            self._records.append(Takeover(self._ticks - 1, row.progress - self._x_start, (RULE_COLLISION,),
                                          _copy(self._frame), math.nan, float(sim.time),
                                          (float(pos[0]), float(pos[1]))))
        return list(self._records)


def _copy(frame: np.ndarray | None) -> np.ndarray:
    return NO_FRAME if frame is None else np.array(frame, copy=True)
