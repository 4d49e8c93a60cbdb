"""Fitting the watching pilot to a sitting: a known pilot's wariness and delays come back out."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT
from orchardnav.pilot.fit import fit_watching_pilot
from orchardnav.pilot.intervention import InterventionConfig, WatchingPilot
from orchardnav.sim.geometry import RowState

DT = 1.0 / 30.0
SPEED = 0.6


def _sitting(cfg: InterventionConfig, flights: int = 12, seconds: float = 60.0, seed: int = 0):
    """Flights of a drifting agent watched by a pilot with ``cfg``, who straightens it out."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(flights):
        pilot = WatchingPilot(cfg, np.random.default_rng([seed, k]), DT)
        heading, offset, bias = 0.0, 0.0, rng.choice([-1, 1]) * rng.uniform(0.002, 0.006)
        cols = {"obstacle_ahead": [], "left_margin": [], "right_margin": [], "heading_error": [],
                "controlled_by": []}
        flying = False
        for _ in range(int(seconds / DT)):
            row = RowState(0.0, offset, heading, math.inf, 1.0, 1.0 - offset, 1.0 + offset, False)
            flying = pilot.update(row, SPEED)
            for name in ("obstacle_ahead", "left_margin", "right_margin", "heading_error"):
                cols[name].append(getattr(row, name))
            cols["controlled_by"].append(PILOT if flying else AGENT)
            if flying:
                heading *= 0.9
                offset *= 0.97
            else:
                heading += bias + 0.01 * rng.normal()
            offset += SPEED * math.sin(heading) * DT
        out.append({k: np.asarray(v) for k, v in cols.items()})
    return out


def test_a_known_pilot_is_recovered():
    truth = dataclasses.replace(InterventionConfig().scaled(0.7), reaction_delay=(0.8, 0.05),
                                handback_delay=(1.2, 0.1))
    fit = fit_watching_pilot(_sitting(truth), SPEED, DT)
    assert fit.takeovers >= 20
    assert fit.threshold_scale == pytest.approx(0.7, rel=0.15)
    assert fit.reaction_delay[0] == pytest.approx(0.8, abs=0.2)
    assert fit.handback_delay[0] == pytest.approx(1.2, abs=0.3)
    assert fit.timing_error_s < 0.3
    assert fit.intervention().heading_takeover == pytest.approx(
        InterventionConfig().heading_takeover * fit.threshold_scale)


def test_a_warier_pilot_fits_a_larger_scale():
    wary = fit_watching_pilot(_sitting(InterventionConfig().scaled(1.3)), SPEED, DT)
    lax = fit_watching_pilot(_sitting(InterventionConfig().scaled(0.6)), SPEED, DT)
    assert wary.threshold_scale > 1.5 * lax.threshold_scale


def test_a_sitting_without_what_the_fit_needs_is_refused():
    flight = _sitting(InterventionConfig(), flights=1)[0]
    del flight["heading_error"]
    with pytest.raises(OrchardNavError, match="no heading_error per tick"):
        fit_watching_pilot([flight], SPEED, DT)
    calm = {k: v[:5] for k, v in _sitting(InterventionConfig(), flights=1)[0].items()}
    calm["controlled_by"] = np.array([AGENT] * 5)
    with pytest.raises(OrchardNavError, match="no take-over"):
        fit_watching_pilot([calm], SPEED, DT)
