"""When a watching pilot takes over, and when they hand back.

The pilot watches the agent fly. When the flight is about to become unsafe — the time to reach
an obstacle ahead, or the room left to the side, drops under a threshold, the drone points away
from the row, or the path it is turning onto runs near a tree — and stays so for a reaction
delay, the pilot takes over and flies like the
expert. Once the drone has been safe for a while, the pilot hands back. Delays are drawn per
event and the pilot's sticks carry noise, so it is not a perfect oracle. Seeded.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from orchardnav.sim.geometry import RowState


@dataclass(frozen=True)
class InterventionConfig:
    """Thresholds and timing of the watching pilot."""

    ttc_takeover: float = 2.5
    """Take over when the time to reach an obstacle ahead drops below this, s. Yaw-only
    steering at 0.6 m/s turns on a radius of ≈ 0.8 m, so a pilot who waits until 1.6 s often
    cannot save the drone any more; the paper's pilot always did."""
    side_takeover: float = 0.5
    """…or when the free space to either side of the hull drops below this, m."""
    heading_takeover: float = math.radians(35.0)
    """…or when the heading leaves the row direction by more than this, rad."""
    path_takeover: float = 0.2
    """…or when the path the drone will fly over the next `sim.geometry.PATH_HORIZON_S` (2 s) at
    its speed and turn comes nearer an obstacle than this, m (`RowState.path_clearance`): a person
    sees where a turn is going, not only where the nose points."""
    ttc_safe: float = 4.0
    """Safe again once the time to an obstacle ahead exceeds this, s."""
    side_safe: float = 0.8
    """…and the free space to both sides exceeds this, m."""
    heading_safe: float = math.radians(12.0)
    """…and the heading is within this of the row direction, rad."""
    path_safe: float = 0.35
    """…and the predicted path keeps at least this from every obstacle, m."""
    reaction_delay: tuple[float, float] = (0.35, 0.1)
    """Mean and standard deviation of the delay before taking over, s."""
    alerted_reaction_delay: tuple[float, float] = (0.15, 0.05)
    """Mean and standard deviation of the delay before taking over for a pilot a risk monitor
    has just alerted (``--assist``), s: they are already watching closely, hands on the sticks."""
    handback_delay: tuple[float, float] = (1.5, 0.4)
    """Mean and standard deviation of the time safe before handing back, s."""
    command_noise: float = 0.05
    """Standard deviation of the pilot's stick noise (normalised command)."""
    noise_time_constant: float = 0.5
    """Correlation time of the stick noise, s."""
    threshold_drift: float = 0.0
    """An inconsistent pilot: every threshold is scaled by ``exp(d)``, ``d`` a slow random walk
    (Ornstein–Uhlenbeck) of this stationary standard deviation, drawn afresh for each flight
    (> 1: warier, takes over sooner; < 1: laxer). 0: a consistent pilot."""
    drift_time_constant: float = 60.0
    """Correlation time of that drift, s: a sitting's mood, not a tick's."""

    def __post_init__(self) -> None:
        if self.ttc_safe < self.ttc_takeover or self.side_safe < self.side_takeover:
            raise ValueError("safe thresholds must be at least the take-over thresholds")
        if self.heading_safe > self.heading_takeover:
            raise ValueError("heading_safe must not exceed heading_takeover")
        if self.path_safe < self.path_takeover:
            raise ValueError("path_safe must be at least path_takeover")
        if min(self.reaction_delay) < 0 or min(self.handback_delay) < 0 or self.command_noise < 0 \
                or min(self.alerted_reaction_delay) < 0:
            raise ValueError(f"delays and noise must be ≥ 0, got {self}")
        if self.threshold_drift < 0 or self.drift_time_constant <= 0:
            raise ValueError(f"threshold_drift must be ≥ 0 and drift_time_constant > 0, got {self}")

    def scaled(self, factor: float) -> InterventionConfig:
        """These settings with every threshold (take-over and safe) times ``factor`` > 0."""
        return dataclasses.replace(
            self, ttc_takeover=self.ttc_takeover * factor, side_takeover=self.side_takeover * factor,
            heading_takeover=self.heading_takeover * factor, ttc_safe=self.ttc_safe * factor,
            side_safe=self.side_safe * factor, heading_safe=self.heading_safe * factor,
            path_takeover=self.path_takeover * factor, path_safe=self.path_safe * factor)


RULE_OBSTACLE = "obstacle_ahead"
"""Take-over rule: the time to reach an obstacle ahead is under ``ttc_takeover``."""
RULE_SIDE = "side"
"""Take-over rule: the free space to one side of the hull is under ``side_takeover``."""
RULE_HEADING = "heading"
"""Take-over rule: the heading leaves the row direction by more than ``heading_takeover``."""
RULE_PATH = "path"
"""Take-over rule: the predicted path comes within ``path_takeover`` of an obstacle."""
RULES: tuple[str, ...] = (RULE_OBSTACLE, RULE_SIDE, RULE_HEADING, RULE_PATH)
"""The take-over rules, in the order `unsafe_reasons` reports them."""
RULE_COLLISION = "collision"
"""Not a rule the pilot watches: the reason recorded for a collision while the agent flew."""


def unsafe_reasons(row: RowState, speed: float, cfg: InterventionConfig) -> tuple[str, ...]:
    """The take-over rules that hold this tick (a subset of `RULES`, in its order).

    Args:
        row: the drone's situation in its row.
        speed: forward-speed setpoint, m/s (floored at 0.05 for the time to an obstacle).
        cfg: the thresholds.

    Returns:
        The names of the rules that hold; empty when the flight looks safe to the pilot.
    """
    ttc = row.obstacle_ahead / max(speed, 0.05)
    side = min(row.left_margin, row.right_margin)
    holds = (ttc < cfg.ttc_takeover, side < cfg.side_takeover, abs(row.heading_error) > cfg.heading_takeover,
             row.path_clearance < cfg.path_takeover)
    return tuple(rule for rule, h in zip(RULES, holds, strict=True) if h)


def is_unsafe(row: RowState, speed: float, cfg: InterventionConfig) -> bool:
    """True when a watching pilot would judge the flight about to become unsafe."""
    return bool(unsafe_reasons(row, speed, cfg))


def is_safe(row: RowState, speed: float, cfg: InterventionConfig) -> bool:
    """True when the pilot would trust the agent with the drone again (with hysteresis)."""
    ttc = row.obstacle_ahead / max(speed, 0.05)
    side = min(row.left_margin, row.right_margin)
    return (ttc > cfg.ttc_safe and side > cfg.side_safe and abs(row.heading_error) < cfg.heading_safe
            and row.path_clearance > cfg.path_safe)


class WatchingPilot:
    """The take-over/hand-back decision, one tick at a time.

    Args:
        cfg: thresholds and timing.
        rng: generator for delays and stick noise.
        ctrl_dt: control period, s.
    """

    def __init__(self, cfg: InterventionConfig, rng: np.random.Generator, ctrl_dt: float) -> None:
        self.cfg = cfg
        self.rng = rng
        self.ctrl_dt = ctrl_dt
        # the drift draws from a generator of its own, so a consistent pilot's stream is unchanged
        self._drift_rng = (np.random.default_rng(rng.bit_generator.seed_seq.spawn(1)[0])
                           if cfg.threshold_drift > 0 else None)
        self.drift = 0.0
        """Log of the current threshold factor (`InterventionConfig.threshold_drift`)."""
        # so does the alerted delay: flights without a monitor draw exactly as before
        self._alert_rng = np.random.default_rng(rng.bit_generator.seed_seq.spawn(1)[0])
        self.reset()

    def _draw(self, mean_std: tuple[float, float], rng: np.random.Generator | None = None) -> int:
        """A delay drawn from (mean, std) s, as a whole number of ticks (at least 0.1 s)."""
        delay = max(0.1, float((rng or self.rng).normal(*mean_std)))
        return max(1, math.ceil(delay / self.ctrl_dt - 1e-9))

    def reset(self) -> None:
        """The agent flies; nothing has been seen yet."""
        self.in_control = False
        self.reaction_s = math.nan
        """How long the rules had held when the pilot last took over, s (NaN: not yet)."""
        self._timer = 0
        self._delay = self._draw(self.cfg.reaction_delay)
        self._alerted_delay = self._draw(self.cfg.alerted_reaction_delay, self._alert_rng)
        self.noise = 0.0
        if self._drift_rng is not None:
            self.drift = self.cfg.threshold_drift * float(self._drift_rng.normal())

    def thresholds(self) -> InterventionConfig:
        """The thresholds in force this tick (drifted for an inconsistent pilot)."""
        if self._drift_rng is None:
            return self.cfg
        return self.cfg.scaled(math.exp(self.drift))

    def _advance_drift(self) -> None:
        if self._drift_rng is None:
            return
        a = math.exp(-self.ctrl_dt / self.cfg.drift_time_constant)
        kick = self.cfg.threshold_drift * math.sqrt(1 - a * a) * float(self._drift_rng.normal())
        self.drift = a * self.drift + kick

    def update(self, row: RowState, speed: float, alerted: bool = False) -> bool:
        """Watch one tick; returns True while the pilot is in control. ``alerted``: a risk
        monitor has alerted the pilot, who then reacts after the shorter of their delays."""
        self._advance_drift()
        cfg = self.thresholds()
        if not self.in_control:
            self._timer = self._timer + 1 if is_unsafe(row, speed, cfg) else 0
            delay = min(self._delay, self._alerted_delay) if alerted else self._delay
            if self._timer >= delay:
                self.reaction_s = self._timer * self.ctrl_dt
                self.in_control, self._timer = True, 0
                self._delay = self._draw(self.cfg.handback_delay)
        else:
            self._timer = self._timer + 1 if is_safe(row, speed, cfg) else 0
            if self._timer >= self._delay:
                self.in_control, self._timer = False, 0
                self._delay = self._draw(self.cfg.reaction_delay)
                self._alerted_delay = self._draw(self.cfg.alerted_reaction_delay, self._alert_rng)
        return self.in_control

    def stick_noise(self) -> float:
        """Correlated noise on the pilot's command this tick."""
        a = math.exp(-self.ctrl_dt / self.cfg.noise_time_constant)
        self.noise = a * self.noise + self.cfg.command_noise * math.sqrt(1 - a * a) * float(self.rng.normal())
        return self.noise
