"""`pilot.step.SharedControl` tick by tick, without MuJoCo: a stand-in simulator (time, position,
speed, the row state) and a stand-in pilot around a real `WatchingPilot`."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from orchardnav.keys import AGENT, PILOT
from orchardnav.pilot.intervention import RULE_COLLISION, RULE_HEADING, InterventionConfig, WatchingPilot
from orchardnav.pilot.step import NO_FRAME, SharedControl
from orchardnav.sim.geometry import RowState

DT = 0.1
SPEED = 0.6
SAFE = math.radians(0.0)
UNSAFE = math.radians(60.0)  # past every pilot's heading threshold (35° by default)


def _row(progress: float, heading: float) -> RowState:
    return RowState(progress=progress, lateral_offset=0.0, heading_error=heading, obstacle_ahead=math.inf,
                    clearance=2.0, left_margin=1.5, right_margin=1.5, collided=False)


class _Sim:
    """The simulator as the step reads it: flight time, position, speed, the row state."""

    def __init__(self) -> None:
        self.cfg = SimpleNamespace(ctrl_dt=DT)
        self.speed = SPEED
        self.time = 0.0
        self.collided = False
        self.data = SimpleNamespace(qpos=np.zeros(7))
        self.row = _row(0.0, SAFE)

    def row_state(self) -> RowState:
        return self.row

    def advance(self, heading: float) -> None:
        """The next tick's state: 0.06 m further on, at ``heading`` rad off the row."""
        self.time += DT
        self.data.qpos[0] += SPEED * DT
        self.row = _row(float(self.data.qpos[0]), heading)


class _Pilot:
    """The simulated pilot without the expert: commands 0.5, a real take-over model."""

    def __init__(self, cfg: InterventionConfig | None = None, seed: int = 0,
                 limit: float | None = None) -> None:
        self.watch = WatchingPilot(cfg or InterventionConfig(), np.random.default_rng(seed), DT)
        self.limit = limit

    def reset(self) -> None:
        self.watch.reset()

    def command(self, sim: Any) -> float:
        return 0.5

    def demo_perturbation(self, sim: Any) -> float:
        return 0.0

    def speed_limit(self) -> float | None:
        return self.limit


HEADINGS = [SAFE] * 5 + [UNSAFE] * 12 + [SAFE] * 40 + [UNSAFE] * 12 + [SAFE] * 40
"""A flight: safe, veering off (the pilot takes over), safe long enough to hand back, again."""


def _fly(control: SharedControl, decide: list[bool] | None = None) -> tuple[list[bool], _Sim]:
    """Step ``control`` through `HEADINGS`; a person decides when ``decide`` is given."""
    sim, flown = _Sim(), []
    control.reset()
    for k, heading in enumerate(HEADINGS):
        sim.advance(heading)
        person = None if decide is None else decide[k]
        tick = control.step(sim, -0.3, person=person, person_command=0.2)  # type: ignore[arg-type]
        flown.append(tick.pilot)
        assert tick.who == (PILOT if tick.pilot else AGENT)
        assert tick.command == ((0.5 if decide is None else 0.2) if tick.pilot else -0.3)
    return flown, sim


def test_the_simulated_pilot_takes_over_and_hands_back_and_each_is_recorded():
    pilot = _Pilot()
    control = SharedControl(pilot)
    flown, _ = _fly(control)
    records = control.finish()
    assert control.takeovers == len(records) == 2 and control.handbacks == 2
    starts = [k for k in range(1, len(flown)) if flown[k] and not flown[k - 1]]
    for t, k in zip(records, starts, strict=True):
        assert t.tick == k and t.rules == (RULE_HEADING,)
        assert t.time_s == pytest.approx((k + 1) * DT)
        assert t.xy_world[0] == pytest.approx((k + 1) * SPEED * DT)
        assert t.x_m == pytest.approx(k * SPEED * DT)  # from the first tick
        assert t.reaction_s > 0 and t.frame is NO_FRAME
        back = next(j for j in range(k, len(flown)) if not flown[j])
        assert t.handback_s == pytest.approx((back + 1) * DT)
    assert records[-1].reaction_s == pytest.approx(pilot.watch.reaction_s)  # the pilot's own delay


def test_a_person_mirroring_the_simulated_pilot_gets_the_same_records():
    """A person's take-over is recorded as the simulated pilot's: the rules that held then (on the
    thresholds given) and how long they had."""
    sim_control = SharedControl(_Pilot())
    flown, _ = _fly(sim_control)
    person_control = SharedControl(None, rules=InterventionConfig())
    mirrored, _ = _fly(person_control, decide=flown)
    assert mirrored == flown
    assert [t.as_dict() for t in person_control.finish()] == [t.as_dict() for t in sim_control.finish()]


def test_a_person_may_take_over_when_no_rule_holds():
    control = SharedControl(None)
    sim = _Sim()
    for k in range(4):
        sim.advance(SAFE)
        tick = control.step(sim, 0.0, person=k >= 2, person_command=0.1)  # type: ignore[arg-type]
    assert tick.pilot and tick.pilot_command == 0.1
    (t,) = control.finish()
    assert t.rules == () and math.isnan(t.reaction_s) and t.tick == 2 and math.isnan(t.handback_s)
    assert t.as_dict()["reaction_s"] is None and t.as_dict()["handback_s"] is None


def test_the_simulated_pilot_s_records_use_its_own_thresholds():
    """A wary pilot (8°) takes over at 10° off the row: its record says heading, where the default
    thresholds (35°) would have seen no rule hold."""
    wary = InterventionConfig(heading_takeover=math.radians(8), heading_safe=math.radians(3))
    control = SharedControl(_Pilot(wary), rules=InterventionConfig())
    sim = _Sim()
    for _ in range(20):
        sim.advance(math.radians(10))
        control.step(sim, 0.0)  # type: ignore[arg-type]
    (t,) = control.finish()
    assert t.rules == (RULE_HEADING,)


def test_the_pilot_keeps_the_drone_while_the_agent_cannot_take_it_back():
    control = SharedControl(_Pilot())
    sim = _Sim()
    for heading in [UNSAFE] * 12:
        sim.advance(heading)
        control.step(sim, 0.0)  # type: ignore[arg-type]
    assert control.flying
    for _ in range(60):  # safe for 6 s, but no offboard setpoints
        sim.advance(SAFE)
        assert control.step(sim, 0.0, can_hand_back=False).pilot  # type: ignore[arg-type]
    for _ in range(60):
        sim.advance(SAFE)
        control.step(sim, 0.0)  # type: ignore[arg-type]
    assert not control.flying and control.handbacks == 1


def test_a_collision_while_the_agent_flew_is_recorded_once_with_the_last_frame():
    control = SharedControl(None)
    sim = _Sim()
    frame = np.full((4, 6, 3), 7, np.uint8)
    for _ in range(3):
        sim.advance(SAFE)
        control.step(sim, 0.0, frame=frame)  # type: ignore[arg-type]
    sim.collided = True
    (t,) = control.finish(sim)  # type: ignore[arg-type]
    assert control.finish(sim) == [t]  # type: ignore[arg-type]
    assert t.collision and t.rules == (RULE_COLLISION,) and t.tick == 2 and control.takeovers == 0
    assert np.array_equal(t.frame, frame) and t.frame is not frame


def test_a_demonstration_is_the_pilot_s_on_every_tick():
    control = SharedControl(_Pilot(), shared=False)
    sim = _Sim()
    for heading in HEADINGS:
        sim.advance(heading)
        tick = control.step(sim, None)  # type: ignore[arg-type]
        assert tick.pilot and tick.command == tick.pilot_command == 0.5
    assert control.finish() == []
    with pytest.raises(ValueError, match="one pilot"):
        SharedControl(_Pilot()).step(sim, 0.0, person=True)  # type: ignore[arg-type]


def test_a_pilot_that_slows_the_drone_slows_it_only_while_it_flies():
    """`OrchardSim.slow_to` is the flying pilot's speed limit on its ticks, and None on the agent's
    (the pilot's own wish while the agent flies does not reach the drone)."""
    control, sim = SharedControl(_Pilot(limit=0.2)), _Sim()
    for heading in HEADINGS:
        sim.advance(heading)
        tick = control.step(sim, -0.3)  # type: ignore[arg-type]
        assert sim.slow_to == (0.2 if tick.pilot else None)
    demo = SharedControl(_Pilot(limit=0.2), shared=False)
    demo.step(sim)  # type: ignore[arg-type]
    assert sim.slow_to == 0.2  # the pilot alone flies every tick
