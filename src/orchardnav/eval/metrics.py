"""Metrics of flights under shared control (paper, Sec. 5): pure functions of per-tick arrays.

A flight is described by ``x`` (N,) — position along the row, m — and ``pilot`` (N,) — True
where the pilot flew that tick — plus its outcome. A *failure* of the agent is a take-over
(an agent tick followed by a pilot tick) or a collision while the agent flew.

* Intervention rate. The paper computes it per flight as the fraction of the flight's time the
  pilot was in control; ticks are evenly spaced (30 Hz), so it is pilot ticks / ticks. An
  iteration's rate pools its agent flights: Σ pilot ticks / Σ ticks, i.e. the share of the
  iteration's flying time the pilot had to fly (long and short flights weigh by their time).
  Both are reported; the per-flight values feed the box plot and the t-tests.
* Interventions per 100 m: take-overs / distance flown along the row × 100.
* Distance before a failure: the agent-flown distance from the start of the flight (or from
  the pilot's hand-back) to each failure, m. Runs that end at the end of the row without a
  failure are censored, so the mean distance between failures is taken as the agent-flown
  distance / failures (the usual estimator for censored runs; ``None`` with no failure).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

COMMAND_BINS = np.linspace(-1.0, 1.0, 21)
"""Bin edges of the command histograms, normalised command."""


def autonomous_runs(x: np.ndarray, pilot: np.ndarray, collided: bool = False) -> list[tuple[float, bool]]:
    """The agent's runs of a flight as (distance along the row, m; ended in a failure).

    Args:
        x: (N,) position along the row, m.
        pilot: (N,) True where the pilot flew.
        collided: the flight ended in a collision (a failure if the agent was flying).
    """
    x = np.asarray(x, dtype=np.float64)
    pilot = np.asarray(pilot, dtype=bool)
    if x.shape != pilot.shape or x.ndim != 1:
        raise ValueError(f"x and pilot must be equal-length 1-D arrays, got {x.shape} and {pilot.shape}")
    runs: list[tuple[float, bool]] = []
    n, i = len(x), 0
    while i < n:
        if pilot[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and not pilot[j + 1]:
            j += 1
        # The run is agent ticks i..j; it ends in a take-over when a pilot tick follows.
        end = j + 1 if j + 1 < n else j
        failed = j + 1 < n or collided
        runs.append((float(x[end] - x[i]), failed))
        i = j + 1
    return runs


def flight_metrics(
    x: np.ndarray, pilot: np.ndarray, outcome: str, distance: float | None = None
) -> dict[str, Any]:
    """Per-flight metrics (plain numbers for JSON).

    Args:
        x: (N,) position along the row, m.
        pilot: (N,) True where the pilot flew.
        outcome: ``complete``, ``collision`` or ``timeout``.
        distance: distance flown along the row, m (default: from ``x``).
    """
    x = np.asarray(x, dtype=np.float64)
    pilot = np.asarray(pilot, dtype=bool)
    n = len(pilot)
    runs = autonomous_runs(x, pilot, collided=outcome == "collision")
    interventions = int(np.sum(pilot[1:] & ~pilot[:-1])) + int(n > 0 and pilot[0])
    if distance is None:
        distance = float(x[-1] - x[0]) if n else 0.0
    failures = [d for d, failed in runs if failed]
    agent_distance = float(sum(d for d, _ in runs))
    return {
        "ticks": n,
        "pilot_ticks": int(pilot.sum()),
        "intervention_rate": float(pilot.mean()) if n else 0.0,
        "interventions": interventions,
        "distance_m": float(distance),
        "agent_distance_m": agent_distance,
        "interventions_per_100m": 100.0 * interventions / distance if distance > 0 else None,
        "failures": len(failures),
        "failure_distances_m": failures,
        "outcome": outcome,
    }


def command_histogram(commands: np.ndarray, pilot: np.ndarray) -> dict[str, list]:
    """Counts of the commands flown by the agent and by the pilot in ``COMMAND_BINS``."""
    commands = np.clip(np.asarray(commands, dtype=np.float64), -1.0, 1.0)
    pilot = np.asarray(pilot, dtype=bool)
    agent_counts, _ = np.histogram(commands[~pilot], COMMAND_BINS)
    pilot_counts, _ = np.histogram(commands[pilot], COMMAND_BINS)
    return {"bins": COMMAND_BINS.tolist(), "agent": agent_counts.tolist(), "pilot": pilot_counts.tolist()}


def pooled_metrics(flights: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """An iteration's metrics from its flights' ``flight_metrics``.

    ``intervention_rate`` pools the ticks (Σ pilot / Σ ticks); ``intervention_rates`` lists the
    per-flight values (the paper's box plots).
    """
    ticks = sum(f["ticks"] for f in flights)
    pilot = sum(f["pilot_ticks"] for f in flights)
    distance = sum(f["distance_m"] for f in flights)
    agent_distance = sum(f["agent_distance_m"] for f in flights)
    interventions = sum(f["interventions"] for f in flights)
    failures = [d for f in flights for d in f["failure_distances_m"]]
    rates = [f["intervention_rate"] for f in flights]
    return {
        "flights": len(flights),
        "ticks": ticks,
        "pilot_ticks": pilot,
        "intervention_rate": pilot / ticks if ticks else 0.0,
        "intervention_rates": rates,
        "intervention_rate_mean": float(np.mean(rates)) if rates else 0.0,
        "intervention_rate_std": float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0,
        "interventions": interventions,
        "distance_m": distance,
        "agent_distance_m": agent_distance,
        "interventions_per_100m": 100.0 * interventions / distance if distance > 0 else None,
        "failures": len(failures),
        "failure_distances_m": failures,
        "mean_distance_between_failures_m": agent_distance / len(failures) if failures else None,
        "collisions": sum(f["outcome"] == "collision" for f in flights),
        "completed": sum(f["outcome"] == "complete" for f in flights),
    }


def distance_before_failure(flight: dict[str, Any]) -> float:
    """A flight's distance flown before a failure (paper, Sec. 5.2), m: the agent-flown distance
    per failure, ``agent_distance_m / failures``. A flight without a failure counts its whole
    agent-flown distance (censored at the row's end: a lower bound).

    Args:
        flight: the flight's `flight_metrics`.
    """
    return float(flight["agent_distance_m"]) / max(1, int(flight["failures"]))


def alone_metrics(flights: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Flights the agent flew alone, from their ``flight_metrics``: how far each got along the
    row before its failure (a collision, or a timeout: turned back or stuck), m; a flight that
    reached the row's end is censored at its length."""
    distances = [float(f["distance_m"]) for f in flights]
    return {
        "flights": len(flights),
        "distances_m": distances,
        "distance_m_mean": float(np.mean(distances)) if distances else 0.0,
        "distance_m_std": float(np.std(distances, ddof=1)) if len(distances) > 1 else 0.0,
        "completed": sum(f["outcome"] == "complete" for f in flights),
        "collisions": sum(f["outcome"] == "collision" for f in flights),
        "timeouts": sum(f["outcome"] == "timeout" for f in flights),
    }


def welch_ttest(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Welch's two-sample t-test (unequal variances), two-sided: t, p and degrees of freedom.

    The paper compares per-flight intervention rates of two controllers this way (α = 10 %).
    """
    from scipy import stats

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        raise ValueError(f"each sample needs ≥ 2 values, got {len(a)} and {len(b)}")
    res = stats.ttest_ind(a, b, equal_var=False)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1)) if va + vb > 0 else math.nan
    return {"t": float(res.statistic), "p": float(res.pvalue), "dof": float(dof)}


def student_ttest(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Student's two-sample t-test (pooled, equal variances), two-sided: t, p and degrees of freedom.

    The degrees of freedom are ``len(a) + len(b) - 2``, always an integer; the p-values of the paper's
    t-test table (Sec. 4.2) follow from its t-scores at integer degrees of freedom: this test.

    Args:
        a: (Na,) one controller's per-flight values (e.g. intervention rates).
        b: (Nb,) the other's.

    Raises:
        ValueError: a sample with fewer than 2 values.
    """
    from scipy import stats

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        raise ValueError(f"each sample needs ≥ 2 values, got {len(a)} and {len(b)}")
    res = stats.ttest_ind(a, b, equal_var=True)
    return {"t": float(res.statistic), "p": float(res.pvalue), "dof": float(len(a) + len(b) - 2)}


def paired_ttest(differences: Sequence[float]) -> dict[str, float | None]:
    """Paired t-test, two-sided, of per-flight differences (one controller less another on the
    same flights) against 0: t, p and degrees of freedom; t and p are None with fewer than two
    differences or when they are all equal (no spread to test against)."""
    from scipy import stats

    d = np.asarray(differences, dtype=np.float64).reshape(-1)
    if len(d) < 2 or float(d.std(ddof=1)) == 0.0:
        return {"t": None, "p": None, "dof": float(max(len(d) - 1, 0))}
    res = stats.ttest_1samp(d, 0.0)
    return {"t": float(res.statistic), "p": float(res.pvalue), "dof": float(len(d) - 1)}


def sample_summary(values: Sequence[float]) -> dict[str, Any]:
    """Mean, spread and the 95 % confidence interval of the mean of per-flight values (JSON-ready).

    The interval is Student's: mean ± t₀.₉₇₅(n − 1) · std / √n. With one value the interval is
    the value itself and ``std`` is 0; with none, ``mean``, ``std`` and ``ci95`` are None.

    Args:
        values: (N,) per-flight values, any unit (the summary keeps it).

    Returns:
        ``{"values": [...], "n", "mean", "std" (ddof 1), "ci95": [lo, hi]}``, plain floats.

    Raises:
        ValueError: a value that is not a finite number.
    """
    from scipy import stats

    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if not np.isfinite(x).all():
        raise ValueError(f"values must be finite numbers, got {x[~np.isfinite(x)].tolist()}")
    n = len(x)
    if n == 0:
        return {"values": [], "n": 0, "mean": None, "std": None, "ci95": None}
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n) if n > 1 else 0.0
    return {"values": x.tolist(), "n": n, "mean": mean, "std": std, "ci95": [mean - half, mean + half]}


def histogram_intersection(p_counts: Sequence[float], q_counts: Sequence[float]) -> float:
    """Overlap of two histograms over the same bins: Σ min(p / Σp, q / Σq), in [0, 1].

    1 means the two normalised histograms are identical, 0 that they share no bin.

    Args:
        p_counts: (K,) counts (or weights) of one distribution, ≥ 0.
        q_counts: (K,) counts of the other, over the same K bins.

    Raises:
        ValueError: shapes differ, a count is negative or not finite, or a histogram is empty
            (total 0): the overlap of an empty distribution is undefined, so it is refused
            rather than returned as NaN.
    """
    p = np.asarray(p_counts, dtype=np.float64).reshape(-1)
    q = np.asarray(q_counts, dtype=np.float64).reshape(-1)
    if p.shape != q.shape:
        raise ValueError(f"histograms need the same bins, got {p.shape} and {q.shape} counts")
    for name, h in (("p_counts", p), ("q_counts", q)):
        if not np.isfinite(h).all() or (h < 0).any():
            raise ValueError(f"{name} must be finite and ≥ 0, got {h.tolist()}")
        if h.sum() <= 0:
            raise ValueError(f"{name} is empty (total 0): no distribution to compare")
    return float(np.minimum(p / p.sum(), q / q.sum()).sum())


def _check_alpha_power(alpha: float, power: float) -> None:
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if not alpha < power < 1.0:
        raise ValueError(f"power must be in (alpha, 1) = ({alpha}, 1), got {power}")


def ttest_power(effect: float, n_per_group: int, alpha: float = 0.1) -> float:
    """Power of a two-sided two-sample Student t-test with ``n_per_group`` values per group.

    Under a true standardised difference ``effect`` (Cohen's d) the t-score follows a noncentral
    t with 2n − 2 degrees of freedom and noncentrality d · √(n / 2).

    Args:
        effect: Cohen's d, difference of the means / the common standard deviation.
        n_per_group: values in each group, ≥ 2.
        alpha: significance level (the paper's is 10 %).
    """
    from scipy import stats

    if n_per_group < 2:
        raise ValueError(f"n_per_group must be ≥ 2, got {n_per_group}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    dof = 2 * n_per_group - 2
    nc = abs(effect) * math.sqrt(n_per_group / 2.0)
    crit = stats.t.ppf(1.0 - alpha / 2.0, dof)
    return float(stats.nct.sf(crit, dof, nc) + stats.nct.cdf(-crit, dof, nc))


def detectable_effect(n_per_group: int, alpha: float = 0.1, power: float = 0.8) -> float:
    """The smallest Cohen's d a two-sided two-sample Student t-test detects at ``power``.

    Args:
        n_per_group: flights per controller, ≥ 2.
        alpha: significance level (the paper's is 10 %).
        power: probability of rejecting the null hypothesis when the effect is real.

    Returns:
        d: the difference of the mean per-flight values, in common standard deviations.
    """
    from scipy.optimize import brentq

    if n_per_group < 2:
        raise ValueError(f"n_per_group must be ≥ 2, got {n_per_group}")
    _check_alpha_power(alpha, power)
    hi = 1.0
    while ttest_power(hi, n_per_group, alpha) < power:
        hi *= 2.0
    return float(brentq(lambda d: ttest_power(d, n_per_group, alpha) - power, 0.0, hi, xtol=1e-10))


def flights_needed(effect: float, alpha: float = 0.1, power: float = 0.8) -> int:
    """The smallest number of flights per controller at which a two-sided two-sample Student
    t-test detects a standardised difference ``effect`` (Cohen's d) with ``power``.

    Args:
        effect: Cohen's d, ≠ 0 (its sign does not matter).
        alpha: significance level (the paper's is 10 %).
        power: wanted probability of rejecting the null hypothesis.

    Returns:
        n per group, ≥ 2.
    """
    if not math.isfinite(effect) or effect == 0.0:
        raise ValueError(f"effect must be a finite non-zero Cohen's d, got {effect}")
    _check_alpha_power(alpha, power)
    # Power grows with n: double to bracket the answer, then bisect.
    lo, hi = 1, 2
    while ttest_power(effect, hi, alpha) < power:
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ttest_power(effect, mid, alpha) >= power:
            hi = mid
        else:
            lo = mid
    return hi
