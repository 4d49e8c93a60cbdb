"""Failure analysis: missing trees found where trees are absent, failures classified by what lay around."""

import dataclasses

import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.eval.failures import (
    failure_causes,
    failure_summary,
    flight_orchard,
    missing_tree_slots,
    row_end_x,
)
from orchardnav.eval.rollout import FlightResult, FlightSpec
from orchardnav.pilot.intervention import (
    RULE_COLLISION,
    RULE_HEADING,
    RULE_OBSTACLE,
    RULE_PATH,
    RULE_SIDE,
    RULES,
)
from orchardnav.world import make_orchard
from orchardnav.world.conditions import FlightConditions


def _expected_missing(spec, lane):
    """Missing slots from the trees' own indices (independent of their jittered positions)."""
    n = int(round(spec.row_length / spec.tree_spacing)) + 1
    out = []
    for line in (lane, lane + 1):
        present = {t.index for t in spec.trees if t.row == line}
        out += [i * spec.tree_spacing for i in range(n) if i not in present]
    return np.sort(out)


def test_a_full_orchard_misses_no_tree_and_a_removed_tree_is_found():
    spec = make_orchard(preset="mixed", seed=4, missing_rate=0.0, row_length=30.0)
    for lane in range(spec.n_lanes):
        assert missing_tree_slots(spec, lane).size == 0
    gone = next(t for t in spec.trees if t.row == 3 and t.index == 2)
    holed = dataclasses.replace(spec, trees=tuple(t for t in spec.trees if t is not gone))
    np.testing.assert_allclose(missing_tree_slots(holed, 2), [2 * spec.tree_spacing])  # line 3 bounds lane 2
    np.testing.assert_allclose(missing_tree_slots(holed, 3), [2 * spec.tree_spacing])  # … and lane 3
    assert missing_tree_slots(holed, 1).size == 0 and missing_tree_slots(holed, 4).size == 0


@pytest.mark.parametrize("preset", ["mixed", "almond"])
def test_missing_slots_match_the_trees_left_out(preset):
    spec = make_orchard(preset=preset, seed=7, missing_rate=0.3, row_length=40.0)
    assert sum(_expected_missing(spec, lane).size for lane in range(spec.n_lanes)) > 5
    for lane in range(spec.n_lanes):
        np.testing.assert_allclose(missing_tree_slots(spec, lane), _expected_missing(spec, lane))


def test_missing_slots_refuse_a_lane_that_does_not_exist():
    spec = make_orchard(preset="mixed", seed=0, row_length=10.0)
    with pytest.raises(OrchardNavError, match="does not exist"):
        missing_tree_slots(spec, spec.n_lanes)


def _result(conditions, xs, takeovers, key="f0", outcome="complete"):
    xy = np.c_[xs, np.full(len(xs), (conditions.row + 0.5) * 6.10)]
    pilot = np.zeros(len(xs), bool)
    for t in takeovers:
        if t["rules"] != [RULE_COLLISION]:
            pilot[t["tick"]:t["tick"] + 5] = True  # the pilot flies a while, then hands back
    metrics = {"outcome": outcome, "distance_m": float(xs[-1] - xs[0]), "takeovers": takeovers}
    spec = FlightSpec(key=key, controller="runs/x", conditions=conditions)
    return FlightResult(spec, metrics, xy, pilot, np.zeros(len(xs)), takeovers=takeovers)


def test_failures_are_classified_near_a_missing_tree_and_near_the_row_end():
    cond = FlightConditions(row=2, row_length=20.0, missing_rate=0.0, orchard_seed=1)
    spec = flight_orchard(cond)
    gone = next(t for t in spec.trees if t.row == 2 and t.index == 2)  # x ≈ 9.14
    holed = dataclasses.replace(spec, trees=tuple(t for t in spec.trees if t is not gone))
    end = row_end_x(holed, 2)
    assert abs(end - spec.row_length) < 0.5
    xs = np.linspace(-2.0, 20.0, 221)  # 0.1 m a tick, world x = -2 + 0.1 tick
    takeovers = [
        {"tick": 70, "x_m": 7.0, "rules": [RULE_OBSTACLE]},  # x = 5: 4.1 m from the gap
        {"tick": 90, "x_m": 9.0, "rules": [RULE_SIDE, RULE_HEADING]},  # x = 7: 2.1 m from it
        {"tick": 170, "x_m": 17.0, "rules": [RULE_COLLISION]},  # x = 15: < 4 m before the end
    ]
    causes = failure_causes(_result(cond, xs, takeovers), holed)
    assert [c["near_missing_tree"] for c in causes] == [False, True, False]
    assert [c["near_row_end"] for c in causes] == [False, False, True]
    assert [c["collision"] for c in causes] == [False, False, True]
    assert causes[1]["rules"] == [RULE_SIDE, RULE_HEADING] and causes[1]["x_m"] == 9.0
    np.testing.assert_allclose([c["x_world"] for c in causes], [5.0, 7.0, 15.0])
    c = causes[0]
    assert (c["season"], c["time_of_day"], c["weather"], c["preset"], c["row"]) == (
        "summer", "noon", "sunny", "mixed", 2)
    # The orchard the flight flew has no gap: nothing is near a missing tree there.
    assert not any(c["near_missing_tree"] for c in failure_causes(_result(cond, xs, takeovers)))
    with pytest.raises(ValueError, match="outside"):
        failure_causes(_result(cond, xs, [{"tick": 221, "x_m": 0.0, "rules": []}]), holed)


def test_failure_summary_counts_per_cause_and_condition():
    holey = FlightConditions(row=1, row_length=30.0, missing_rate=0.3, orchard_seed=7,
                             season="autumn", time_of_day="morning", weather="windy")
    gaps = missing_tree_slots(flight_orchard(holey), 1)
    gap = float(gaps[gaps > 1.0][0])  # a gap to fail next to, inside the track
    xs = np.linspace(-2.0, 30.0, 321)
    at_gap = int(round((gap + 2.0) * 10))
    a = _result(holey, xs, [
        {"tick": at_gap, "x_m": xs[at_gap] + 2.0, "rules": [RULE_OBSTACLE, RULE_SIDE]},
        {"tick": 320, "x_m": 32.0, "rules": [RULE_COLLISION]},
    ], key="a", outcome="collision")
    clean = FlightConditions(row=2, row_length=20.0, missing_rate=0.0)
    b = _result(clean, np.linspace(-2.0, 20.0, 221), [], key="b")
    s = failure_summary([a, b])
    assert s["flights"] == 2 and s["failures"] == 2 and s["collisions"] == 1
    assert s["distance_m"] == pytest.approx(32.0 + 22.0)
    assert s["failures_per_100m"] == pytest.approx(200.0 / 54.0)
    end = row_end_x(flight_orchard(holey), 1)
    assert s["near_missing_tree"] == 1 + int(np.any(np.abs(gaps - 30.0) <= 3.0))
    assert s["near_row_end"] == int(xs[at_gap] >= end - 4.0) + 1
    assert s["by_rule"] == {RULE_OBSTACLE: 1, RULE_SIDE: 1, RULE_HEADING: 0, RULE_PATH: 0}
    assert set(s["by_rule"]) == set(RULES)  # collisions are counted apart
    assert s["by_season"] == {"spring": 0, "summer": 0, "autumn": 2, "winter": 0}
    assert s["by_time_of_day"] == {"morning": 2, "noon": 0, "afternoon": 0}
    assert s["by_weather"] == {"sunny": 0, "cloudy": 0, "windy": 2}
    assert s["by_season_time_of_day"]["autumn"]["morning"] == 2
    assert s["distance_by_season_time_of_day"]["summer"]["noon"] == pytest.approx(22.0)  # mixed: summer
    empty = failure_summary([b])
    assert empty["failures"] == 0 and empty["failures_per_100m"] == 0.0
    assert failure_summary([])["failures_per_100m"] is None


def test_failure_summary_warns_about_failures_without_records():
    old = _result(FlightConditions(row=2, row_length=20.0), np.linspace(-2.0, 20.0, 221), [], key="old")
    old.metrics["failures"] = 2  # counted by flight_metrics, but the file kept no take-overs
    with pytest.warns(UserWarning, match="old"):
        assert failure_summary([old])["failures"] == 0
