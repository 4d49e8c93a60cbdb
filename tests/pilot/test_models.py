"""The pilot variants: each changes only what it says, and a consistent pilot's draws stay as they were."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.pilot.intervention import InterventionConfig, WatchingPilot
from orchardnav.pilot.models import PILOT_MODELS, pilot_model
from orchardnav.pilot.shared_control import PilotConfig
from orchardnav.sim.geometry import RowState

DT = 1.0 / 30.0
SAFE = RowState(0.0, 0.0, 0.0, math.inf, 1.0, 1.0, 1.0, False)
SIDE_0_6 = RowState(0.0, 0.3, 0.0, math.inf, 0.5, 0.6, 1.2, False)  # 0.6 m free on one side


def _takeover_tick(cfg: InterventionConfig, seed: int, danger_at: int = 30) -> int:
    """First tick the pilot flies, with the drone in danger (heading 60° off) from ``danger_at`` on."""
    pilot = WatchingPilot(cfg, np.random.default_rng(seed), DT)
    danger = RowState(0.0, 0.0, math.radians(60.0), math.inf, 1.0, 1.0, 1.0, False)
    for t in range(600):
        if pilot.update(SAFE if t < danger_at else danger, 0.6):
            return t
    raise AssertionError("never took over")


def test_default_is_the_pilot_of_every_flight():
    assert pilot_model("default") == PilotConfig()
    assert set(PILOT_MODELS) == {"default", "late", "inconsistent"}


def test_the_late_pilot_notices_the_same_danger_later():
    default = [_takeover_tick(PilotConfig().intervention, s) for s in range(20)]
    late = [_takeover_tick(pilot_model("late").intervention, s) for s in range(20)]
    assert np.mean(late) - np.mean(default) == pytest.approx((0.9 - 0.35) / DT, rel=0.25)
    assert pilot_model("late").intervention.ttc_takeover == PilotConfig().intervention.ttc_takeover


def test_the_inconsistent_pilots_thresholds_drift_but_its_delays_are_drawn_as_before():
    cfg = pilot_model("inconsistent").intervention
    factors = []
    for seed in range(12):
        watch, plain = WatchingPilot(cfg, np.random.default_rng(seed), DT), WatchingPilot(
            PilotConfig().intervention, np.random.default_rng(seed), DT)
        assert watch._delay == plain._delay  # the drift has its own generator
        factors.append(watch.thresholds().side_takeover / PilotConfig().intervention.side_takeover)
        start = watch.drift
        for _ in range(int(30 / DT)):
            watch.update(SAFE, 0.6)
        assert watch.drift != start
    assert np.std(np.log(factors)) == pytest.approx(0.25, rel=0.5)
    # 0.6 m free is safe enough for a lax pilot and not for a wary one
    judged = set()
    for seed in range(40):
        watch = WatchingPilot(cfg, np.random.default_rng(seed), DT)
        judged.add(any(watch.update(SIDE_0_6, 0.6) for _ in range(30)))
    assert judged == {True, False}


def test_a_consistent_pilot_has_no_drift():
    watch = WatchingPilot(PilotConfig().intervention, np.random.default_rng(0), DT)
    watch.update(SAFE, 0.6)
    assert watch.drift == 0.0 and watch.thresholds() is watch.cfg


def test_an_unknown_pilot_is_named():
    with pytest.raises(OrchardNavError, match="unknown pilot 'sleepy'"):
        pilot_model("sleepy")


def test_scaled_keeps_the_hysteresis():
    cfg = InterventionConfig().scaled(0.7)
    assert cfg.side_safe >= cfg.side_takeover and cfg.heading_safe <= cfg.heading_takeover
