"""Rollout metrics: intervention rate, interventions per 100 m, distance before failure, t-test."""

import math

import numpy as np
import pytest

from orchardnav.eval.metrics import (
    autonomous_runs,
    command_histogram,
    detectable_effect,
    flight_metrics,
    flights_needed,
    histogram_intersection,
    paired_ttest,
    pooled_metrics,
    sample_summary,
    student_ttest,
    ttest_power,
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


def test_student_ttest_matches_scipy_and_pools_the_variances():
    from scipy import stats

    rng = np.random.default_rng(1)
    a, b = rng.normal(0.3, 0.3, 5), rng.normal(0.1, 0.05, 15)  # the small sample the wide one
    r = student_ttest(a, b)
    ref = stats.ttest_ind(a, b, equal_var=True)
    assert r["t"] == pytest.approx(ref.statistic) and r["p"] == pytest.approx(ref.pvalue)
    assert r["dof"] == 18.0
    w = welch_ttest(a, b)  # unequal variances and sizes: the two tests disagree
    assert r["t"] != pytest.approx(w["t"], rel=0.05) and r["p"] != pytest.approx(w["p"], rel=0.5)
    assert abs(r["dof"] - w["dof"]) > 1.0
    with pytest.raises(ValueError, match="≥ 2"):
        student_ttest([0.1, 0.2], [0.3])


def test_the_paired_ttest_is_scipys_on_the_same_flights_and_refuses_no_spread():
    from scipy import stats

    rng = np.random.default_rng(2)
    a = rng.normal(5.0, 2.0, 12)
    b = a + rng.normal(-0.8, 0.5, 12)  # the same flights, b a little lower: paired it is clear
    r = paired_ttest(b - a)
    ref = stats.ttest_rel(b, a)
    assert r["t"] == pytest.approx(ref.statistic) and r["p"] == pytest.approx(ref.pvalue)
    assert r["dof"] == 11.0 and r["p"] < welch_ttest(b, a)["p"]  # pairing takes the flights' spread out
    assert paired_ttest([1.0, 1.0, 1.0]) == {"t": None, "p": None, "dof": 2.0}
    assert paired_ttest([0.5])["p"] is None and paired_ttest([])["dof"] == 0.0


def test_student_and_welch_agree_on_equal_sizes_and_variances():
    a = np.array([0.1, 0.2, 0.3, 0.4])
    b = a + 0.15  # same spread, same size: same t; Welch's dof is then Student's
    r, w = student_ttest(a, b), welch_ttest(a, b)
    assert r["t"] == pytest.approx(w["t"]) and r["p"] == pytest.approx(w["p"])
    assert w["dof"] == pytest.approx(r["dof"])


def test_the_papers_p_value_is_students_on_about_10_flights_each():
    # The t-test table, VAE vs baseline1, iteration 1: t = 1.3125, p = 0.2058 → Student's t at 18 dof
    # (10 + 10 flights − 2).
    from scipy import stats

    assert round(2 * stats.t.sf(1.3125, 18), 2) == round(0.2058, 2)
    assert 2 * stats.t.sf(1.3125, 18) == pytest.approx(0.2058, abs=1e-4)


@pytest.mark.parametrize(
    ("t", "p", "digit", "dof"),
    [(1.3125, 0.2058, 1e-4, 18), (3.3187, 0.00507, 1e-5, 14), (3.7547, 0.00274, 1e-5, 12),  # vs b1
     (2.8887, 0.00941, 1e-5, 19), (3.1981, 0.00644, 1e-5, 14), (1.9527, 0.07458, 1e-5, 12)],  # b2
)
def test_every_t_test_table_p_value_fits_one_integer_dof(t, p, digit, dof):
    # Each (t, p) pair of the paper's t-test table (iterations 1, 2, 3 against each baseline)
    # reproduces to within its last printed digit at one integer dof and at no neighbour, i.e.
    # Student's test on n_a + n_b − 2 flights: 20-21 in iteration 1, 16 in 2, 14 in 3.
    from scipy import stats

    assert 2 * stats.t.sf(t, dof) == pytest.approx(p, abs=digit)
    assert 2 * stats.t.sf(t, dof + 1) != pytest.approx(p, abs=digit)
    assert 2 * stats.t.sf(t, dof - 1) != pytest.approx(p, abs=digit)


def test_sample_summary_gives_students_95_percent_interval():
    from scipy import stats

    s = sample_summary([0.1, 0.2, 0.3, 0.6])
    assert s["n"] == 4 and s["values"] == [0.1, 0.2, 0.3, 0.6]
    assert s["mean"] == pytest.approx(0.3) and s["std"] == pytest.approx(np.std([0.1, 0.2, 0.3, 0.6], ddof=1))
    lo, hi = stats.t.interval(0.95, 3, loc=0.3, scale=s["std"] / 2)
    assert s["ci95"] == pytest.approx([lo, hi])
    assert all(type(v) is float for v in [s["mean"], s["std"], *s["ci95"], *s["values"]])


def test_sample_summary_of_one_and_of_no_values():
    assert sample_summary([0.4]) == {"values": [0.4], "n": 1, "mean": 0.4, "std": 0.0, "ci95": [0.4, 0.4]}
    assert sample_summary([]) == {"values": [], "n": 0, "mean": None, "std": None, "ci95": None}
    with pytest.raises(ValueError, match="finite"):
        sample_summary([0.1, math.nan])


def test_histogram_intersection():
    assert histogram_intersection([1, 2, 3], [2, 4, 6]) == pytest.approx(1.0)  # same shape
    assert histogram_intersection([1, 0], [0, 5]) == 0.0
    assert histogram_intersection([1, 1], [1, 3]) == pytest.approx(0.5 + 0.25)
    with pytest.raises(ValueError, match="empty"):
        histogram_intersection([0, 0], [1, 1])
    with pytest.raises(ValueError, match="same bins"):
        histogram_intersection([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="≥ 0"):
        histogram_intersection([1, -1], [1, 1])


def test_sample_size_for_a_large_effect_is_the_textbook_26_per_group():
    # Cohen's table: d = 0.8, α = 0.05, power 0.8 → 26 per group (n = 25.5 rounded up).
    assert flights_needed(0.8, alpha=0.05, power=0.8) == 26
    assert flights_needed(-0.8, alpha=0.05, power=0.8) == 26
    assert flights_needed(0.5, alpha=0.05, power=0.8) == 64
    assert ttest_power(0.8, 26, 0.05) >= 0.8 > ttest_power(0.8, 25, 0.05)


def test_detectable_effect_inverts_the_power():
    d = detectable_effect(26, alpha=0.05, power=0.8)
    assert ttest_power(d, 26, 0.05) == pytest.approx(0.8, abs=1e-6)
    assert 0.78 < d < 0.8  # 26 flights detect a little less than d = 0.8
    assert flights_needed(d, alpha=0.05) == 26
    assert detectable_effect(10) > detectable_effect(20)  # α = 10 %, the paper's level
    with pytest.raises(ValueError, match="power"):
        detectable_effect(10, alpha=0.1, power=0.05)
    with pytest.raises(ValueError, match="n_per_group"):
        detectable_effect(1)
    with pytest.raises(ValueError, match="effect"):
        flights_needed(0.0)
