"""A watching pilot fitted to a recorded sitting: how wary a person is, and how quickly they act.

The person's take-overs and hand-backs are explained by the simulated pilot's rules
(`intervention.unsafe_reasons`, `is_safe`) with every threshold scaled by one factor ``f`` and a
reaction delay ``D``:

* **The fit.** For each ``f`` on a grid (0.5–2, log-spaced) and ``D`` (0.1–2 s), the rules are
  replayed on each agent-flown stretch of the sitting. A take-over the model makes ``t`` s before
  the person's costs ``t``. One it does not make by then, or one the person never made, costs
  `MISS_S`. The pair with the least mean cost wins.
* **The delays.** The reaction delay's mean and spread are those of the person's take-overs under
  the fitted ``f``: the length of the unsafe stretch that ended in each take-over. The hand-back
  delay is likewise the length of the safe stretch that ended in each hand-back. Switches the
  rules do not explain at that tick are left out of these two.

Inputs are per-tick arrays of one flight: the `RowState` fields the rules read, and who flew.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT
from orchardnav.pilot.intervention import InterventionConfig

ROW_COLUMNS = ("obstacle_ahead", "left_margin", "right_margin", "heading_error")
"""The per-tick `RowState` fields the fit needs (m, m, m, rad)."""
MISS_S = 2.0
"""Cost of a take-over the model misses or invents, s."""
SCALES = np.exp(np.linspace(np.log(0.5), np.log(2.0), 29))
"""Threshold factors tried."""
DELAYS_S = np.arange(0.1, 2.0 + 1e-9, 0.1)
"""Reaction delays tried, s."""


@dataclass(frozen=True)
class PilotFit:
    """The fitted watching pilot and how well it explains the sitting."""

    threshold_scale: float
    """Every threshold times this (> 1: warier than the default pilot)."""
    reaction_delay: tuple[float, float]
    """Mean and standard deviation, s."""
    handback_delay: tuple[float, float]
    """Mean and standard deviation, s."""
    takeovers: int
    """Take-overs in the sitting."""
    handbacks: int
    """Hand-backs the rules explain (the hand-back delay's sample)."""
    timing_error_s: float
    """Mean cost of the fitted pair on the sitting's agent stretches, s."""

    def intervention(self, base: InterventionConfig | None = None) -> InterventionConfig:
        """``base`` (default: `InterventionConfig()`) with the fitted thresholds and delays."""
        base = (base or InterventionConfig()).scaled(self.threshold_scale)
        return dataclasses.replace(base, reaction_delay=self.reaction_delay,
                                   handback_delay=self.handback_delay)


def _masks(flight: Mapping[str, np.ndarray], speed: float,
           cfg: InterventionConfig) -> tuple[np.ndarray, np.ndarray]:
    """(unsafe, safe) per tick under ``cfg``: the rules of `intervention`, vectorised."""
    ttc = np.asarray(flight["obstacle_ahead"], float) / max(speed, 0.05)
    side = np.minimum(np.asarray(flight["left_margin"], float), np.asarray(flight["right_margin"], float))
    heading = np.abs(np.asarray(flight["heading_error"], float))
    unsafe = (ttc < cfg.ttc_takeover) | (side < cfg.side_takeover) | (heading > cfg.heading_takeover)
    safe = (ttc > cfg.ttc_safe) & (side > cfg.side_safe) & (heading < cfg.heading_safe)
    return unsafe, safe


def _run_lengths(mask: np.ndarray) -> np.ndarray:
    """Per tick, how many ticks in a row up to and including it ``mask`` held (0 where it does not)."""
    idx = np.arange(1, len(mask) + 1)
    last_false = np.maximum.accumulate(np.where(mask, 0, idx))
    return idx - last_false


def _stretches(pilot: np.ndarray, who: str) -> list[tuple[int, int, bool]]:
    """(start, end, ended by a switch) of each stretch flown by ``who``: end is the first tick of
    the other's (a switch) or the flight's length."""
    flying = pilot if who == PILOT else ~pilot
    out, i, n = [], 0, len(pilot)
    while i < n:
        if not flying[i]:
            i += 1
            continue
        j = i
        while j < n and flying[j]:
            j += 1
        out.append((i, j, j < n))
        i = j
    return out


def fit_watching_pilot(flights: Sequence[Mapping[str, np.ndarray]], speed: float, dt: float,
                       base: InterventionConfig | None = None) -> PilotFit:
    """Fit the watching pilot to a sitting (module docstring).

    Args:
        flights: per flight, arrays of equal length N: `ROW_COLUMNS` and ``controlled_by``
            (``"agent"``/``"pilot"``), one entry per control tick.
        speed: the flights' forward-speed setpoint, m/s.
        dt: control period, s.
        base: the thresholds scaled (default: `InterventionConfig()`).
    """
    base = base or InterventionConfig()
    prepared = []
    for i, f in enumerate(flights):
        missing = [c for c in (*ROW_COLUMNS, "controlled_by") if c not in f]
        if missing:
            raise OrchardNavError(f"flight {i}: no {', '.join(missing)} per tick (a recording made by "
                                  f"`orchardnav sim fly` has them)")
        who = np.asarray(f["controlled_by"]).astype(str)
        if not set(np.unique(who)) <= {AGENT, PILOT}:
            raise OrchardNavError(f"flight {i}: controlled_by must be {AGENT!r} or {PILOT!r}")
        prepared.append((f, who == PILOT))
    agent_stretches = [_stretches(p, AGENT) for _, p in prepared]
    n_takeovers = sum(end for stretches in agent_stretches for _, _, end in stretches)
    if n_takeovers == 0:
        raise OrchardNavError("the sitting has no take-over: there is nothing to fit a watching pilot to")

    best: tuple[float, float, float] | None = None
    for scale in SCALES:
        cfg = base.scaled(float(scale))
        runs = [_run_lengths(_masks(f, speed, cfg)[0]) for f, _ in prepared]
        for delay in DELAYS_S:
            need = max(1, int(np.ceil(delay / dt - 1e-9)))
            costs = []
            for unsafe_run, stretches in zip(runs, agent_stretches, strict=True):
                for start, end, took_over in stretches:
                    last = end + 1 if took_over else end  # the take-over tick counts as seen
                    hits = np.flatnonzero(unsafe_run[start:last] >= need)
                    if took_over:
                        costs.append(MISS_S if len(hits) == 0 else (end - (start + hits[0])) * dt)
                    else:
                        costs.append(MISS_S if len(hits) else 0.0)
            cost = float(np.mean(costs))
            if best is None or cost < best[0] - 1e-12:
                best = (cost, float(scale), float(delay))
    assert best is not None
    cost, scale, delay = best
    cfg = base.scaled(scale)
    reactions: list[float] = []
    handbacks: list[float] = []
    for f, pilot in prepared:
        unsafe, safe = _masks(f, speed, cfg)
        for who, mask, out in ((AGENT, unsafe, reactions), (PILOT, safe, handbacks)):
            for start, end, switched in _stretches(pilot, who):
                if switched and mask[end]:  # the switch tick is the delay's last, as in WatchingPilot
                    onset = end
                    while onset - 1 >= start and mask[onset - 1]:
                        onset -= 1
                    out.append((end - onset + 1) * dt)
    react = (float(np.mean(reactions)), float(np.std(reactions))) if reactions else (delay, 0.0)
    back = (float(np.mean(handbacks)), float(np.std(handbacks))) if handbacks else base.handback_delay
    return PilotFit(scale, react, back, n_takeovers, len(handbacks), cost)
