"""Rollout metrics: intervention rate, interventions per 100 m, distance before failure, t-test."""

import math

import numpy as np
import pytest

from orchardnav.eval.metrics import (
    autonomous_runs,
    command_histogram,
    flight_metrics,
    pooled_metrics,
    welch_ttest,
)


def test_agent_runs_end_in_take_overs_and_the_last_is_censored():
    x = np.arange(10, dtype=float)  # 1 m a tick
    pilot = np.array([0, 0, 0, 1, 1, 0, 0, 0, 0, 0], bool)
    assert autonomous_runs(x, pilot) == [(3.0, True), (4.0, False)]
    assert autonomous_runs(x, pilot, collided=True) == [(3.0, True), (4.0, True)]


def test_flight_metrics_count_time_under_pilot_and_take_overs():
    x = np.linspace(0.0, 50.0, 100)
    pilot = np.zeros(100, bool)
    pilot[20:30] = True
    pilot[60:65] = True
    m = flight_metrics(x, pilot, "complete")
    assert m["ticks"] == 100 and m["pilot_ticks"] == 15
    assert m["intervention_rate"] == pytest.approx(0.15)
    assert m["interventions"] == 2
    assert m["interventions_per_100m"] == pytest.approx(4.0)
    assert m["failures"] == 2
    assert m["failure_distances_m"][0] == pytest.approx(x[20] - x[0])
    assert m["failure_distances_m"][1] == pytest.approx(x[60] - x[30])


def test_a_flight_the_pilot_starts_in_control_counts_one_intervention():
    m = flight_metrics(np.arange(4.0), np.array([1, 1, 0, 0], bool), "complete")
    assert m["interventions"] == 1 and m["failures"] == 0


def test_pooled_rate_weighs_flights_by_their_ticks():
    a = flight_metrics(np.arange(100.0), np.r_[np.ones(50), np.zeros(50)].astype(bool), "complete")
    b = flight_metrics(np.arange(300.0), np.zeros(300, bool), "complete")
    p = pooled_metrics([a, b])
    assert p["intervention_rate"] == pytest.approx(50 / 400)
    assert p["intervention_rates"] == [0.5, 0.0]
    assert p["intervention_rate_mean"] == pytest.approx(0.25)
    assert p["mean_distance_between_failures_m"] is None  # a pilot start is no agent failure
    assert p["completed"] == 2 and p["collisions"] == 0


def test_mean_distance_between_failures_is_agent_distance_over_failures():
    x = np.arange(10.0)
    m = flight_metrics(x, np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0], bool), "collision")
    p = pooled_metrics([m])
    assert p["failures"] == 2
    assert p["mean_distance_between_failures_m"] == pytest.approx(m["agent_distance_m"] / 2)


def test_command_histogram_splits_agent_and_pilot():
    h = command_histogram(np.array([-1.0, 0.0, 0.05, 1.0]), np.array([0, 0, 1, 1], bool))
    assert sum(h["agent"]) == 2 and sum(h["pilot"]) == 2
    assert len(h["bins"]) == len(h["agent"]) + 1


def test_welch_ttest_matches_scipy_and_gives_welch_dof():
    from scipy import stats

    rng = np.random.default_rng(0)
    a, b = rng.normal(0.3, 0.1, 8), rng.normal(0.1, 0.3, 12)
    r = welch_ttest(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert r["t"] == pytest.approx(ref.statistic) and r["p"] == pytest.approx(ref.pvalue)
    assert 7 <= r["dof"] <= 18 and not math.isnan(r["dof"])
    with pytest.raises(ValueError):
        welch_ttest([0.1], [0.2, 0.3])
