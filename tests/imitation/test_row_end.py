"""The row-end detector: its debounced flag, its labels from the simulator's geometry, and its
fit and judgement on a tiny loop (``orchardnav mission row-end``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from orchardnav.keys import OBS_IMAGE
from orchardnav.models.row_end import (
    RowEndConfig,
    RowEndDetector,
    first_flag,
    load_row_end,
    save_row_end,
)
from orchardnav.models.vae import VAEConfig

SMALL = RowEndConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)), hidden=(4,),
                     threshold=0.5, confirm_ticks=3)


def test_the_flag_rises_after_enough_ticks_in_a_row_and_stays_until_reset(tmp_path):
    assert first_flag(np.array([0.9, 0.9, 0.1, 0.9, 0.9, 0.9, 0.1]), 0.5, 3) == 5
    assert first_flag(np.array([0.9, 0.9, 0.1]), 0.5, 3) is None
    det = RowEndDetector(SMALL)
    with torch.no_grad():
        det.head[-1].weight.zero_()
        det.head[-1].bias.fill_(2.0)  # P = sigmoid(2) ≈ 0.88 on every frame
    obs = {OBS_IMAGE: np.zeros((24, 40, 3), np.uint8)}
    assert det.probability(obs) == pytest.approx(1 / (1 + np.exp(-2.0)), abs=1e-6)
    assert [det.update(obs) for _ in range(4)] == [False, False, True, True]
    det.reset()
    assert not det.flagged and not det.update(obs)
    back = load_row_end(save_row_end(det, tmp_path / "d"))
    assert back.cfg == det.cfg and back.probability(obs) == pytest.approx(det.probability(obs))
    with pytest.raises(ValueError, match="threshold"):
        RowEndConfig(threshold=1.5)


def test_each_tick_is_labelled_with_its_distance_to_the_rows_end(watched_loop):
    from orchardnav.data.reader import FlightDataset
    from orchardnav.eval.failures import flight_orchard, row_end_x
    from orchardnav.imitation.row_end import row_end_distances

    ds = FlightDataset(watched_loop / "dataset")
    for eid in ds.episode_ids:
        d = row_end_distances(watched_loop, ds, eid)
        c = ds.episode(eid).meta.conditions
        assert d is not None and len(d) == ds.episode(eid).n_ticks
        end = row_end_x(flight_orchard(c), c.row)
        assert d[0] == pytest.approx(end + 2.0, abs=0.5)  # the drone starts 2 m before the first tree
        assert d[-1] < 0.0  # a complete flight ends past the last tree


def test_orchardnav_mission_row_end_fits_and_judges_on_a_loop(watched_loop, tmp_path):
    from typer.testing import CliRunner

    from orchardnav.cli.main import app

    res = CliRunner().invoke(app, ["mission", "row-end", "--workdir", str(watched_loop), "--out",
                                   str(tmp_path / "r"), "--horizon-m", "2", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "held out: AUC" in res.output
    rep = json.loads((tmp_path / "r" / "row_end.json").read_text())
    assert set(rep["train_episodes"]).isdisjoint(rep["held_out_episodes"])
    assert rep["held_out"]["flights"] == len(rep["held_out_episodes"]) >= 1
    assert 0.0 <= rep["held_out"]["auc"] <= 1.0 and rep["ticks"]["held_out_row_end"] > 0
    det = load_row_end(tmp_path / "r" / "detector")
    assert det.cfg.horizon_m == 2.0 and det.cfg.threshold == rep["threshold"]


def test_orchardnav_mission_row_end_refuses_a_folder_that_is_no_loop(tmp_path):
    from orchardnav.cli.main import run

    assert run(["mission", "row-end", "--workdir", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert not (tmp_path / "r").exists()
