import math

import numpy as np
import pytest

from orchardnav.eval import risk


def test_takeovers_are_pilot_ticks_after_agent_ticks():
    pilot = np.array([0, 0, 1, 1, 0, 1, 0], bool)
    assert risk.takeover_ticks(pilot).tolist() == [2, 5]
    assert risk.takeover_ticks(np.ones(4, bool)).tolist() == []  # a pilot who flies from the start


def test_labels_mark_the_horizon_before_each_takeover_and_leave_pilot_ticks_out():
    pilot = np.array([0, 0, 0, 0, 1, 1, 0, 0], bool)
    assert risk.risk_labels(pilot, horizon=2).tolist() == [0, 0, 1, 1, -1, -1, 0, 0]
    with pytest.raises(ValueError, match="horizon"):
        risk.risk_labels(pilot, 0)


def test_auc_is_one_for_a_perfect_score_a_half_for_a_constant_and_none_without_both_classes():
    labels = np.array([0, 0, 1, 1, -1])
    assert risk.roc_auc(np.array([0.1, 0.2, 0.8, 0.9, 0.0]), labels) == 1.0
    assert risk.roc_auc(np.array([0.9, 0.8, 0.2, 0.1, 5.0]), labels) == 0.0
    assert risk.roc_auc(np.ones(5), labels) == 0.5
    assert risk.roc_auc(np.arange(3.0), np.array([0, 0, 0])) is None


def test_auc_matches_the_pairwise_definition():
    rng = np.random.default_rng(0)
    s = rng.integers(0, 5, 60).astype(float)  # many ties
    y = rng.integers(0, 2, 60)
    pos, neg = s[y == 1], s[y == 0]
    pairs = (pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()
    assert risk.roc_auc(s, y) == pytest.approx(pairs)


def test_roc_curve_runs_from_the_origin_and_rises():
    rng = np.random.default_rng(1)
    y = rng.integers(0, 2, 200)
    s = y + rng.normal(0, 0.5, 200)
    roc = risk.roc_curve(s, y, points=21)
    assert roc["fpr"][0] == 0.0 and roc["tpr"][0] == 0.0 and roc["fpr"][-1] == 1.0
    assert np.all(np.diff(roc["tpr"]) >= 0) and np.all(np.diff(roc["fpr"]) >= 0)
    assert risk.roc_curve(s, np.zeros(200, int)) == {"fpr": [], "tpr": [], "threshold": []}


def test_alarm_counts_time_the_lead_and_count_false_alarms():
    # ticks:  0  1  2  3  4  5  6  7  8  9
    pilot = np.array([0, 0, 0, 0, 0, 1, 1, 0, 0, 0], bool)
    score = np.array([0, 9, 0, 0, 9, 9, 0, 0, 9, 9], float)
    c = risk.alarm_counts(score, pilot, threshold=5.0, horizon=3, dt=0.5, agent_distance_m=50.0)
    assert c.takeovers == 1 and c.lead_times_s == (0.5,)  # on at tick 4, take-over at 5
    assert c.alarms == 3  # ticks 1, 4, 8
    assert c.false_alarms == 2  # tick 1 is 4 ticks early; tick 8 has no take-over after it
    s = risk.alarm_summary([c, c])
    assert s["takeovers"] == 2 and s["foretold_fraction"] == 1.0 and s["false_alarms_per_100m"] == 4.0


def test_a_takeover_without_an_alarm_in_its_window_is_missed():
    pilot = np.array([0, 0, 0, 0, 1], bool)
    score = np.array([9, 0, 0, 0, 9], float)
    c = risk.alarm_counts(score, pilot, threshold=5.0, horizon=2, dt=0.1, agent_distance_m=1.0)
    assert c.lead_times_s == () and risk.alarm_summary([c])["foretold_fraction"] == 0.0
    with pytest.raises(ValueError, match="one shape"):
        risk.alarm_counts(score[:3], pilot, 5.0, 2, 0.1, 1.0)


def test_the_threshold_is_the_lowest_within_the_false_alarm_budget():
    pilot = np.array([0] * 8 + [1], bool)
    score = np.array([1, 2, 1, 3, 1, 2, 1, 4, 0], float)  # take-over at 8: tick 7 is foretelling
    t = risk.threshold_for_false_alarms([score], [pilot], [100.0], horizon=1, budget_per_100m=0.0)
    assert t == 4.0  # 3 would alarm at tick 3, four ticks early
    t1 = risk.threshold_for_false_alarms([score], [pilot], [100.0], horizon=1, budget_per_100m=1.0)
    assert t1 == 3.0
    none = risk.threshold_for_false_alarms([score], [np.array([0] * 9, bool)], [100.0], 1, 0.0)
    assert none > 4.0 and math.isfinite(none)


def test_an_alarm_that_stays_on_sounds_again_every_horizon():
    pilot = np.zeros(7, bool)
    assert risk.alarm_ticks(np.array([0, 1, 1, 1, 1, 1, 0.0]), pilot, 0.5, repeat=2).tolist() == [1, 3, 5]
    assert risk.alarm_ticks(np.ones(7), pilot | (np.arange(7) == 3), 0.5, repeat=10).tolist() == [0, 4]
    with pytest.raises(ValueError, match="repeat"):
        risk.alarm_ticks(np.ones(7), pilot, 0.5, repeat=0)
