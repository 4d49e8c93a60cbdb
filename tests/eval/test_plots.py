"""Plots are drawn from saved JSON and flight files."""

import json

import numpy as np
import pytest

from orchardnav.eval.failures import failure_summary
from orchardnav.eval.metrics import command_histogram, flight_metrics, pooled_metrics
from orchardnav.eval.plots import (
    command_histograms,
    failure_examples,
    failure_figure,
    flight_map,
    intervention_boxplot,
    trajectory_figure,
)
from orchardnav.eval.rollout import FlightResult, FlightSpec, load_result, save_result
from orchardnav.world.conditions import FlightConditions


def _doc(it, rates):
    flights = [flight_metrics(np.arange(10.0), np.arange(10) < 10 * r, "complete") for r in rates]
    return {"iteration": it, "flights": flights, "rollouts": pooled_metrics(flights),
            "commands": command_histogram(np.linspace(-1, 1, 10), np.arange(10) < 3)}


def test_boxplot_and_histograms_from_metrics_json(tmp_path):
    paths = []
    for it, rates in ((1, [0.5, 0.3]), (2, [0.2, 0.1, 0.0])):
        p = tmp_path / f"m{it}.json"
        p.write_text(json.dumps(_doc(it, rates)))
        paths.append(p)
    assert intervention_boxplot(paths, tmp_path / "box.png").stat().st_size > 1000
    assert command_histograms(paths, tmp_path / "cmd.png").stat().st_size > 1000


def test_flight_result_round_trip_and_map(tmp_path):
    spec = FlightSpec(key="it1-r2-0", controller=str(tmp_path / "runs" / "x"),
                      conditions=FlightConditions(row=2, row_length=10.0))
    xy = np.c_[np.linspace(-2, 10, 50), np.full(50, 9.15)]
    pilot = np.arange(50) > 30
    res = FlightResult(spec, {**flight_metrics(xy[:, 0], pilot, "complete")}, xy, pilot, np.zeros(50))
    save_result(tmp_path, res)
    back = load_result(tmp_path, spec.key)
    assert back.spec == spec and np.array_equal(back.pilot, pilot)
    assert flight_map(back, tmp_path / "map.png").stat().st_size > 1000


def _flight(key, row, takeovers, frames=None, outcome="complete"):
    spec = FlightSpec(key=key, controller="runs/x", conditions=FlightConditions(row=row, row_length=20.0))
    xs = np.linspace(-2.0, 20.0, 221)
    xy = np.c_[xs, np.full(len(xs), (row + 0.5) * 6.10) + 0.3 * np.sin(xs / 3)]
    pilot = np.zeros(len(xs), bool)
    for t in takeovers:
        pilot[t["tick"]:t["tick"] + 15] = t["rules"] != ["collision"]
    metrics = {**flight_metrics(xs, pilot, outcome), "takeovers": takeovers}
    extra = {} if frames is None else {"takeover_frames": frames}
    return FlightResult(spec, metrics, xy, pilot, np.zeros(len(xs)), takeovers=takeovers, **extra)


def _flights():
    frames = np.random.default_rng(1).integers(0, 256, (3, 24, 32, 3), dtype=np.uint8)
    takeovers = [{"tick": 40, "x_m": 4.0, "rules": ["obstacle_ahead"]},
                 {"tick": 90, "x_m": 9.0, "rules": ["side", "heading"]},
                 {"tick": 150, "x_m": 15.0, "rules": ["heading"]}]
    return [
        _flight("with-frames", 2, takeovers, frames),
        _flight("no-frames", 3, takeovers[:2]),  # take-overs, but no frames kept
        _flight("crash", 1, [{"tick": 220, "x_m": 22.0, "rules": ["collision"]}], frames[:1], "collision"),
        _flight("clean", 4, []),
    ]


def test_trajectory_figure_with_and_without_takeover_frames(tmp_path):
    flights = _flights()
    assert trajectory_figure(flights, tmp_path / "t.png", title="shared control").stat().st_size > 1000
    assert trajectory_figure(flights[1:2], tmp_path / "one.png").stat().st_size > 1000
    assert trajectory_figure(flights, tmp_path / "two.png", max_flights=2).stat().st_size > 1000
    with pytest.raises(ValueError, match="flight"):
        trajectory_figure([], tmp_path / "none.png")


def test_failure_figure_per_controller_including_one_without_failures(tmp_path):
    flights = _flights()
    summaries = {"vae": failure_summary(flights[:3]), "dronet": failure_summary(flights[3:])}
    assert summaries["dronet"]["failures"] == 0
    assert failure_figure(summaries, tmp_path / "f.png").stat().st_size > 1000
    assert failure_figure({"none": failure_summary([])}, tmp_path / "empty.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="summary"):
        failure_figure({}, tmp_path / "x.png")


def test_failure_examples_show_the_frames_by_place(tmp_path):
    flights = _flights()
    assert any(len(f.takeover_frames) for f in flights)
    assert failure_examples(flights, tmp_path / "e.png").stat().st_size > 1000
    assert failure_examples(flights[3:], tmp_path / "none.png", per_place=2).stat().st_size > 1000
    with pytest.raises(ValueError, match="per_place"):
        failure_examples(flights, tmp_path / "x.png", per_place=0)
