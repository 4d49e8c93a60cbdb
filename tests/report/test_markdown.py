"""`report.markdown`: the beyond-the-paper sections from a pooled ``beyond``."""

from __future__ import annotations

from orchardnav.eval.metrics import paired_ttest, sample_summary
from orchardnav.report.markdown import _memory, _mission, _p


def _tested(values: list[float]) -> dict:
    return {**sample_summary(values), "ttest": paired_ttest(values)}


def _memory_doc() -> dict:
    rates = sample_summary([4.0, 5.0, 6.0])
    arm = {"alone_distance_m": sample_summary([20.0, 21.0]), "alone_collisions": 1,
           "alone_collisions_at_gap": 0, "failures_per_100m": rates, "gap_failures_per_100m": rates,
           "gap_failure_share": sample_summary([0.5, 0.4, 0.6]), "gap_tick_share": sample_summary([0.5] * 3)}
    per_flight = {"alone_distance_m": _tested([0.5, -0.5, 1.0, 0.0]),
                  "watched_failures": _tested([-1.0, -1.0, -1.1, -0.9] * 3),
                  "watched_gap_failures": _tested([0.0, -1.0, 0.0, 0.0])}
    return {"arms": {"vae": arm, "vae-memory": arm}, "flights": 4, "rows": [0], "missing_rate": 0.25,
            "paired": per_flight,
            "seed_differences": {"failures_per_100m": _tested([-2.0, -3.0, -2.5]),
                                 "gap_failures_per_100m": _tested([-1.0])}}


def test_the_memory_section_tables_both_arms_and_every_paired_difference():
    text = "\n".join(_memory(_memory_doc()))
    assert "VAE controller with a memory" in text and "VAE controller (no memory)" in text
    assert "| watched: failures per flight | -1.00 (-1.05 – -0.95), n = 12 | < 0.0001 |" in text
    assert "| watched: failures per 100 m, per seed | -2.50 (-3.74 – -1.26), n = 3 | 0.0131 |" in text
    assert "| watched: failures at a gap per 100 m, per seed | -1.00 (-1.00 – -1.00), n = 1 | - |" in text
    assert "per flight" in text and text.count("\n| watched:") == 4


def test_no_memory_section_without_gap_flights_and_p_values_to_four_places():
    assert _memory(None) == [] and _p(0.02223) == "0.0222" and _p(None) == "-"


def test_the_mission_section_puts_each_unit_after_its_mean():
    mission = {"row_end_auc": sample_summary([0.96, 0.98]), "row_end_flag_m": sample_summary([3.0, 3.5]),
               "preset": "walnut", "speed": 0.6, "rows_completed": [4, 6], "rows_planned": [8, 8],
               "outcomes": ["collision", "mission complete"],
               "interventions_per_row": sample_summary([7.0, 5.0]),
               "time_min": sample_summary([17.8, 27.5]), "ended_by_camera": 9, "ended_by_geofence": 1,
               "end_before_m": sample_summary([9.7, 3.5])}
    text = "\n".join(_mission(mission))
    assert "its flag rises 3.2 m (" in text and "), n = 2 before the row's last tree" in text
    assert "4 of 8 (collision), 6 of 8 (mission complete)" in text and "22.6 min (" in text
    assert "the GPS geofence 1; control passed 6.6 m (" in text and _mission(None) == []
