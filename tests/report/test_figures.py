"""The report's figures from synthetic numbers: each is written, and odd groups don't break it."""

from __future__ import annotations

import numpy as np
import pytest

from orchardnav.eval.metrics import COMMAND_BINS
from orchardnav.report.figures import (
    distance_bars,
    prediction_histogram,
    prediction_histograms,
    rate_boxplot,
    speed_plot,
)


def _written(path) -> None:
    assert path.is_file() and path.stat().st_size > 1000


def test_rate_boxplot_with_paper_means_a_single_flight_and_an_empty_iteration(tmp_path):
    rng = np.random.default_rng(0)
    rates = {
        "vae": {it: rng.uniform(0.0, 0.3, 10).tolist() for it in ("1", "2", "3")},
        "ross2013": {"1": [0.25], "2": [], "3": rng.uniform(0.1, 0.4, 4).tolist()},
        "dronet": {"1": rng.uniform(0.2, 0.5, 6).tolist()},  # no iteration 2 or 3 at all
    }
    paper = {"vae": [0.2, 0.15, 0.08], "ross2013": [0.18, None, 0.2]}
    out = rate_boxplot(rates, tmp_path / "rates.png", paper_means=paper)
    assert out == tmp_path / "rates.png"
    _written(out)
    _written(rate_boxplot({"vae": {"1": [0.1]}}, tmp_path / "one.png"))


def test_distance_bars_with_a_single_flight_and_a_missing_controller(tmp_path):
    sections = {
        "training rows": {"vae": [40.0, 55.0, 60.0], "ross2013": [20.0], "dronet": [5.0, 9.0]},
        "unseen rows": {"vae": [30.0, 35.0], "ross2013": []},
    }
    _written(distance_bars(sections, tmp_path / "sub" / "distance.png"))


def test_speed_plot(tmp_path):
    speeds = {"vae": {0.6: [50.0, 60.0], 0.8: [40.0, 44.0, 39.0], 1.0: [30.0]},
              "ross2013": {0.6: [20.0, 25.0], 1.0: []}}
    _written(speed_plot(speeds, tmp_path / "speed.png"))


def test_prediction_histogram_counts_and_intersection():
    labels = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    h = prediction_histogram(labels, labels.copy())
    assert h["bins"] == COMMAND_BINS.tolist() and sum(h["pilot"]) == 5 == sum(h["prediction"])
    assert h["intersection"] == pytest.approx(1.0)
    h = prediction_histogram(labels, np.full(4, 3.0), bins=np.array([-1.0, 0.0, 1.0]))
    assert h["prediction"] == [0, 4]  # out of range → the edge bin
    assert h["intersection"] == pytest.approx(3 / 5)
    assert prediction_histogram(labels, np.zeros(0))["intersection"] is None
    with pytest.raises(ValueError, match="bins"):
        prediction_histogram(labels, labels, bins=np.array([1.0, 0.0]))


def test_prediction_histograms_one_panel_per_controller(tmp_path):
    rng = np.random.default_rng(1)
    labels = np.clip(rng.normal(0, 0.4, 500), -1, 1)
    hists = {"ross2013": prediction_histogram(labels, 0.3 * labels),
             "dronet": prediction_histogram(labels, labels + rng.normal(0, 0.05, 500)),
             "vae": prediction_histogram(labels, np.zeros(0))}  # no predictions: a title says so
    _written(prediction_histograms(hists, tmp_path / "hist.png"))
