"""Plots are drawn from saved JSON and flight files."""

import json

import numpy as np

from orchardnav.eval.metrics import command_histogram, flight_metrics, pooled_metrics
from orchardnav.eval.plots import command_histograms, flight_map, intervention_boxplot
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
