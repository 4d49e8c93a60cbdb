"""How well a per-tick risk score foretells the pilot's take-overs: pure functions of arrays.

A flight is its ``score`` (N,) — one value per control tick, higher is riskier — and ``pilot``
(N,) — True where the pilot flew. A *take-over* is the first pilot tick after an agent tick.
Only agent ticks are judged: once the pilot flies, there is nothing left to foretell.

* **Labels.** An agent tick is *positive* when a take-over follows within ``horizon`` ticks
  (at most ``horizon`` ticks later), else *negative*; pilot ticks are left out (label -1).
* **ROC and AUC** over the labelled ticks: AUC is the chance that a positive tick scores above
  a negative one (ties count half; the Mann–Whitney statistic).
* **Alarms.** The alarm is on at agent ticks where ``score ≥ threshold``; an *alarm* sounds
  each tick it comes on, and again every ``horizon`` ticks while it stays on. An alarm is
  *false* when no take-over follows it within ``horizon`` ticks.
* **Lead time** of a take-over: from the first tick the alarm was on in the ``horizon`` ticks
  before it (within the same stretch of agent flight) to the take-over, s; a take-over with no
  alarm in that window is *missed*.
* **False alarms per 100 m**: false alarms / agent-flown distance × 100.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


def takeover_ticks(pilot: np.ndarray) -> np.ndarray:
    """Indices (K,) of the ticks where the pilot takes over (a pilot tick after an agent tick)."""
    pilot = np.asarray(pilot, dtype=bool)
    return np.flatnonzero(pilot[1:] & ~pilot[:-1]) + 1


def _until_takeover(pilot: np.ndarray) -> np.ndarray:
    """(N,) ticks from each agent tick to the next take-over (inf where none follows, or pilot)."""
    pilot = np.asarray(pilot, dtype=bool)
    n = len(pilot)
    out = np.full(n, np.inf)
    nxt = math.inf
    for i in range(n - 1, -1, -1):
        if pilot[i]:
            nxt = i if i > 0 and not pilot[i - 1] else math.inf
            continue
        out[i] = nxt - i
    return out


def risk_labels(pilot: np.ndarray, horizon: int) -> np.ndarray:
    """(N,) int8: 1 for an agent tick with a take-over at most ``horizon`` ticks later, 0 for
    another agent tick, -1 for a pilot tick."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1 tick, got {horizon}")
    ahead = _until_takeover(pilot)
    labels = np.where(ahead <= horizon, 1, 0).astype(np.int8)
    labels[np.asarray(pilot, dtype=bool)] = -1
    return labels


def roc_auc(score: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve of ``score`` for ``labels`` (1/0; -1 ignored); None without
    both a positive and a negative tick."""
    score, labels = np.asarray(score, dtype=np.float64), np.asarray(labels)
    keep = labels >= 0
    s, y = score[keep], labels[keep] == 1
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    # average ranks over ties (1-based)
    _, first, counts = np.unique(sorted_s, return_index=True, return_counts=True)
    avg = first + (counts + 1) / 2.0
    ranks[order] = np.repeat(avg, counts)
    u = ranks[y].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def roc_curve(score: np.ndarray, labels: np.ndarray, points: int = 101) -> dict[str, list[float]]:
    """``{"fpr", "tpr", "threshold"}`` at ``points`` thresholds (the score's quantiles over the
    labelled ticks, descending), each a list; empty lists without both classes."""
    score, labels = np.asarray(score, dtype=np.float64), np.asarray(labels)
    keep = labels >= 0
    s, y = score[keep], labels[keep] == 1
    if not y.any() or y.all():
        return {"fpr": [], "tpr": [], "threshold": []}
    thresholds = np.unique(np.quantile(s, np.linspace(0.0, 1.0, points)))[::-1]
    tpr = [float((s[y] >= t).mean()) for t in thresholds]
    fpr = [float((s[~y] >= t).mean()) for t in thresholds]
    return {"fpr": [0.0, *fpr], "tpr": [0.0, *tpr], "threshold": [math.inf, *map(float, thresholds)]}


def alarm_ticks(score: np.ndarray, pilot: np.ndarray, threshold: float, repeat: int) -> np.ndarray:
    """Indices of the ticks where an alarm sounds: an agent tick with ``score ≥ threshold``
    whose previous tick was not one, and every ``repeat`` ticks after while the alarm stays
    on (a warning that keeps sounding, so a score that is always high is always wrong)."""
    if repeat < 1:
        raise ValueError(f"repeat must be >= 1 tick, got {repeat}")
    on = (np.asarray(score) >= threshold) & ~np.asarray(pilot, dtype=bool)
    idx = np.arange(len(on))
    comes_on = on & ~np.concatenate([[False], on[:-1]])
    run_start = np.maximum.accumulate(np.where(comes_on, idx, 0))  # start of each tick's run
    return np.flatnonzero(on & ((idx - run_start) % repeat == 0))


@dataclass(frozen=True)
class AlarmCounts:
    """One flight's alarms against its take-overs."""

    takeovers: int
    """Take-overs in the flight."""
    lead_times_s: tuple[float, ...]
    """Lead time of each take-over the alarm foretold, s."""
    alarms: int
    """Alarms sounded."""
    false_alarms: int
    """Alarms no take-over followed within the horizon."""
    agent_distance_m: float
    """Distance the agent flew, m."""


def alarm_counts(score: np.ndarray, pilot: np.ndarray, threshold: float, horizon: int,
                 dt: float, agent_distance_m: float) -> AlarmCounts:
    """Lead times and false alarms of one flight (module docstring); ``dt`` s a tick."""
    score, pilot = np.asarray(score, dtype=np.float64), np.asarray(pilot, dtype=bool)
    if score.shape != pilot.shape:
        raise ValueError(f"score {score.shape} and pilot {pilot.shape} must have one shape")
    on = (score >= threshold) & ~pilot
    leads = []
    takeovers = takeover_ticks(pilot)
    for k in takeovers:
        start = k - 1
        while start > 0 and not pilot[start - 1] and k - start < horizon:
            start -= 1  # the window: at most `horizon` agent ticks right before the take-over
        hits = np.flatnonzero(on[start:k])
        if hits.size:
            leads.append(float((k - (start + hits[0])) * dt))
    starts = alarm_ticks(score, pilot, threshold, horizon)
    ahead = _until_takeover(pilot)
    false = int(np.sum(ahead[starts] > horizon)) if starts.size else 0
    return AlarmCounts(len(takeovers), tuple(leads), int(starts.size), false,
                       float(agent_distance_m))


def alarm_summary(counts: Sequence[AlarmCounts]) -> dict[str, Any]:
    """Pooled over flights: take-overs, the share foretold, lead times (median, mean, s) and
    false alarms per 100 m of agent flight."""
    takeovers = sum(c.takeovers for c in counts)
    leads = [t for c in counts for t in c.lead_times_s]
    false = sum(c.false_alarms for c in counts)
    dist = sum(c.agent_distance_m for c in counts)
    return {
        "flights": len(counts),
        "takeovers": takeovers,
        "foretold": len(leads),
        "foretold_fraction": len(leads) / takeovers if takeovers else None,
        "lead_time_s_median": float(np.median(leads)) if leads else None,
        "lead_time_s_mean": float(np.mean(leads)) if leads else None,
        "lead_times_s": leads,
        "alarms": sum(c.alarms for c in counts),
        "false_alarms": false,
        "agent_distance_m": dist,
        "false_alarms_per_100m": 100.0 * false / dist if dist > 0 else None,
    }


def threshold_for_false_alarms(scores: Sequence[np.ndarray], pilots: Sequence[np.ndarray],
                               distances_m: Sequence[float], horizon: int, budget_per_100m: float,
                               candidates: int = 200) -> float:
    """The lowest threshold (of ``candidates`` quantiles of the agent ticks' scores) whose
    false alarms per 100 m over these flights stay within ``budget_per_100m``; the highest
    score seen (plus a hair) when none does."""
    if budget_per_100m < 0:
        raise ValueError(f"budget_per_100m must be >= 0, got {budget_per_100m}")
    agent = np.concatenate([np.asarray(s, dtype=np.float64)[~np.asarray(p, dtype=bool)]
                            for s, p in zip(scores, pilots, strict=True)])
    if agent.size == 0:
        raise ValueError("no agent ticks to choose a threshold on")
    total = sum(distances_m)
    ahead = [_until_takeover(p) for p in pilots]
    for t in np.unique(np.quantile(agent, np.linspace(0.0, 1.0, candidates), method="inverted_cdf")):
        false = sum(int(np.sum(a[alarm_ticks(s, p, t, horizon)] > horizon))
                    for s, p, a in zip(scores, pilots, ahead, strict=True))
        if total > 0 and 100.0 * false / total <= budget_per_100m:
            return float(t)
    return float(np.nextafter(agent.max(), math.inf))
