"""Fitting the baselines on a tiny recorded dataset; their run folders fly as controllers."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from train_helpers import bar_frame, fast_trainer, fly_training_rows_alone

from orchardnav.controller import Controller
from orchardnav.data.reader import FlightDataset
from orchardnav.data.torch import Demonstrations
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models.checkpoint import read_provenance, read_run_config
from orchardnav.models.dronet import DroNetConfig, DroNetController, SteeringMap
from orchardnav.models.features import Ross2013FeatureConfig, frame_features
from orchardnav.models.keras_dronet import WEIGHTS_ENV, load_keras_dronet
from orchardnav.models.registry import BASELINES, load_controller
from orchardnav.models.ross2013 import Ross2013Config, Ross2013Controller
from orchardnav.train import config_type, default_config, train_baseline
from orchardnav.train.dronet import DroNetTrainConfig, PretrainedDroNetTrainConfig
from orchardnav.train.registry import TRAINING
from orchardnav.train.ross2013 import Ross2013TrainConfig, demonstration_features

torch.set_num_threads(1)

WEIGHTS = Path(
    os.environ.get(
        WEIGHTS_ENV,
        Path(__file__).parents[2].parent / "shared/pretrained/dronet/model_weights.h5",
    )
)
needs_weights = pytest.mark.skipif(
    not WEIGHTS.is_file(),
    reason=f"DroNet Keras weights not found at {WEIGHTS} (set ${WEIGHTS_ENV})",
)
ROSS_FEATURES = Ross2013FeatureConfig(image_size=64, grid=(2, 2), flow_levels=1)
ROSS_FLOW_FEATURES = dataclasses.replace(ROSS_FEATURES, flow=True)


def _obs(pos: float, seed: int = 0) -> dict:
    return {
        OBS_IMAGE: bar_frame(pos, np.random.default_rng(seed)),
        OBS_STATE: np.zeros(STATE_DIM, np.float32),
    }


def _ross_cfg(**kw) -> Ross2013TrainConfig:
    base = dict(
        model=Ross2013Config(ROSS_FEATURES),
        alphas=(1.0, 100.0, 1e4),
        cv_folds=3,
        val_fraction=0.25,
        progress=False,
    )
    base.update(kw)
    return Ross2013TrainConfig(**base)


def test_every_registered_baseline_has_a_training_and_no_other() -> None:
    assert set(TRAINING) == set(BASELINES)
    for name in BASELINES:
        assert isinstance(default_config(name), config_type(name))


def test_default_config_overrides_fields_and_refuses_bad_ones() -> None:
    assert default_config("ross2013", cv_folds=3).cv_folds == 3
    with pytest.raises(OrchardNavError, match="ross2013: .*cv_folds"):
        default_config("ross2013", cv_folds=1)
    with pytest.raises(OrchardNavError, match="dronet: "):
        default_config("dronet", no_such_field=1)


def test_ross2013_flow_uses_the_previous_tick_whoever_flew_it(tiny_dataset) -> None:
    ds = FlightDataset(tiny_dataset)
    demos = Demonstrations(ds, [0], size=64, progress=False)  # pilot ticks: 3 of every 4
    feats, groups = demonstration_features(demos, Ross2013Config(ROSS_FLOW_FEATURES))
    assert feats.shape == (12, ROSS_FLOW_FEATURES.dim) and set(groups) == {0}
    i = next(k for k in range(len(demos)) if demos.index(k)[1] == 4)  # tick 3 was the agent's
    frames = demos.cache.frames(0)
    now, prev = (np.asarray(frames[t]).transpose(1, 2, 0) for t in (4, 3))
    np.testing.assert_allclose(feats[i], frame_features(now, prev, ROSS_FLOW_FEATURES))
    first = feats[[k for k in range(len(demos)) if demos.index(k)[1] == 0][0]]
    assert np.all(first.reshape(4, -1)[:, -5:] == 0.0)  # first tick: no flow


def test_ross2013_features_are_described_once_per_tick(tiny_dataset, tmp_path, monkeypatch) -> None:
    import orchardnav.train.ross2013 as ross

    ds = FlightDataset(tiny_dataset)
    demos = Demonstrations(ds, [0], size=64, progress=False, cache_dir=tmp_path / "cache")
    cfg = Ross2013Config(ROSS_FLOW_FEATURES)
    first, _ = demonstration_features(demos, cfg)
    assert any((tmp_path / "cache").glob("ross2013-*/*.npz"))

    def fail(*args, **kwargs):
        raise AssertionError("described again")

    monkeypatch.setattr(ross, "sequence_features", fail)
    again, _ = demonstration_features(demos, cfg)
    np.testing.assert_array_equal(first, again)
    with pytest.raises(AssertionError, match="described again"):  # mirrored: other features
        demonstration_features(demos, cfg, mirror=True)


def test_ross2013_run_fits_and_flies(tiny_dataset, tmp_path) -> None:
    run = train_baseline("ross2013", tiny_dataset, tmp_path / "ross", _ross_cfg())
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["alpha"] in (1.0, 100.0, 1e4) and metrics["n_features"] == ROSS_FEATURES.dim
    assert metrics["val_mse"] < 0.1  # the commands vary by ≈ 0.21: it reads the bar
    prov = read_provenance(run)
    assert prov.n_train == 12 * len(prov.train_episodes) and prov.n_val > 0
    ctrl = load_controller(run)
    assert isinstance(ctrl, Ross2013Controller) and isinstance(ctrl, Controller)
    ctrl.reset()
    left, right = ctrl.select_action(_obs(0.2)), ctrl.select_action(_obs(0.8))
    assert -1.0 <= right < left <= 1.0  # bar on the left → turn right (negative)
    with pytest.raises(OrchardNavError, match="already holds a run"):
        train_baseline("ross2013", tiny_dataset, run, _ross_cfg())
    with pytest.raises(OrchardNavError, match="nothing to resume"):
        train_baseline("ross2013", tiny_dataset, tmp_path / "r2", _ross_cfg(), resume=True)


def _dronet_cfg(epochs: int = 2) -> DroNetTrainConfig:
    return DroNetTrainConfig(
        model=DroNetConfig(image_size=32, widths=(4, 8, 8)),
        trainer=fast_trainer(epochs=epochs, max_steps_per_epoch=2),
        frame_size=32,
    )


def test_dronet_run_trains_with_the_policy_trainer_and_flies(tiny_dataset, tmp_path) -> None:
    run = train_baseline("dronet", tiny_dataset, tmp_path / "dronet", _dronet_cfg())
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 2 and "val_mse" in json.loads(lines[-1])
    cfg = read_run_config(run, "dronet")
    assert cfg.extra["frame_size"] == 32 and cfg.model_config["image_size"] == 32
    ctrl = load_controller(run)
    assert isinstance(ctrl, DroNetController) and isinstance(ctrl, Controller)
    assert not ctrl.model.training
    a = ctrl.select_action(_obs(0.3))
    assert -1.0 <= a <= 1.0 and a == ctrl.select_action(_obs(0.3))


def test_resuming_a_finished_dronet_run_changes_nothing(tiny_dataset, tmp_path) -> None:
    run = train_baseline("dronet", tiny_dataset, tmp_path / "d", _dronet_cfg(epochs=1))
    before = load_controller(run).select_action(_obs(0.6))
    train_baseline("dronet", tiny_dataset, run, _dronet_cfg(epochs=1), resume=True)
    assert load_controller(run).select_action(_obs(0.6)) == before


@needs_weights
def test_pretrained_run_flies_the_converted_weights(tmp_path) -> None:
    cfg = PretrainedDroNetTrainConfig(weights=str(WEIGHTS), steering=SteeringMap(gain=1.0))
    run = train_baseline("dronet-pretrained", None, tmp_path / "pre", cfg)
    assert read_provenance(run).parent == str(WEIGHTS.resolve())
    ctrl = load_controller(run)
    assert isinstance(ctrl, DroNetController)
    direct = DroNetController(load_keras_dronet(WEIGHTS), SteeringMap(gain=1.0))
    obs = _obs(0.4)
    assert ctrl.select_action(obs) == pytest.approx(direct.select_action(obs), abs=1e-6)


@needs_weights
def test_pretrained_finetune_starts_from_the_keras_weights(tiny_dataset, tmp_path) -> None:
    cfg = PretrainedDroNetTrainConfig(
        weights=str(WEIGHTS),
        finetune=True,
        trainer=fast_trainer(epochs=1, batch_size=4, max_steps_per_epoch=1),
    )
    run = train_baseline("dronet-pretrained", tiny_dataset, tmp_path / "ft", cfg)
    tuned = load_controller(run).model.state_dict()
    orig = load_keras_dronet(WEIGHTS).state_dict()
    diff = {k: float((tuned[k].double() - orig[k].double()).abs().max()) for k in orig}
    assert max(diff.values()) > 0  # one Adam step moved the weights …
    assert diff["stem.weight"] < 1e-2  # … a little, from the Keras ones


def test_bad_baseline_requests_are_project_errors(tiny_dataset, tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(WEIGHTS_ENV, raising=False)
    with pytest.raises(OrchardNavError, match="unknown baseline"):
        train_baseline("resnet50", tiny_dataset, tmp_path / "x")
    with pytest.raises(OrchardNavError, match="weights"):
        train_baseline("dronet-pretrained", tiny_dataset, tmp_path / "y")
    with pytest.raises(OrchardNavError, match="takes a"):
        train_baseline("dronet", tiny_dataset, tmp_path / "z", _ross_cfg())
    cfg = PretrainedDroNetTrainConfig(weights=str(tmp_path / "missing.h5"))
    with pytest.raises(OrchardNavError, match="not found"):
        train_baseline("dronet-pretrained", None, tmp_path / "w", cfg)


def test_cli_trains_each_baseline_with_generated_flags(tiny_dataset, tmp_path) -> None:
    from typer.testing import CliRunner

    from orchardnav.cli.flags import flags_of
    from orchardnav.cli.main import app
    from orchardnav.cli.train import style_of

    for name in BASELINES:
        assert all(f.help for f in flags_of(config_type(name), style_of(config_type(name)))), name
    runner = CliRunner()
    common = ["--data", str(tiny_dataset), "--val-fraction", "0.25", "--no-progress"]
    res = runner.invoke(
        app,
        [
            "train",
            "baseline",
            "ross2013",
            "--out",
            str(tmp_path / "r"),
            *common,
            "--features-image-size",
            "64",
            "--cv-folds",
            "2",
        ],
    )
    assert res.exit_code == 0, res.output
    assert read_run_config(tmp_path / "r", "ross2013").model_config["features"]["image_size"] == 64
    res = runner.invoke(
        app,
        [
            "train",
            "baseline",
            "dronet",
            "--out",
            str(tmp_path / "d"),
            *common,
            "--image-size",
            "32",
            "--frame-size",
            "32",
            "--epochs",
            "1",
            "--batch-size",
            "8",
            "--device",
            "cpu",
            "--max-steps-per-epoch",
            "1",
        ],
    )
    assert res.exit_code == 0, res.output
    assert isinstance(load_controller(tmp_path / "d"), DroNetController)


# --- closed loop (slow) -------------------------------------------------------------------

CLOSED_LOOP_FLIGHTS = 6
"""Unwatched flights per controller (rows 0–5 of the training orchard, one each, in the
conditions each was demonstrated in)."""


@pytest.fixture(scope="module")
def closed_loop_runs(tmp_path_factory):
    """The quick profile's pilot demonstrations (6 rows × 20 m), and both baselines fitted on
    them: ross2013 as configured by default, dronet at the quick profile's 96 px camera with
    its trainer (a 128 px ResNet-8 trains too slowly on a 2-core CPU for a test)."""

    from orchardnav.data.reader import FlightDataset
    from orchardnav.imitation import DATASET_DIR, aggregate, quick_profile, roll_out
    from orchardnav.imitation.profile import demonstrations_only

    workdir = tmp_path_factory.mktemp("baselines_closed_loop")
    profile = demonstrations_only(quick_profile())
    aggregate(workdir, roll_out(profile, 0, workdir, workers=None, progress=False))
    ds = FlightDataset(workdir / DATASET_DIR)
    ross = train_baseline("ross2013", ds, workdir / "ross2013", Ross2013TrainConfig(progress=False))
    side = profile.sim.image_width
    dronet_cfg = DroNetTrainConfig(
        model=DroNetConfig(image_size=side),
        frame_size=side,
        # lr 1e-3 trained it at 64 px; at 96 px it saturates the steering's tanh in the first
        # epoch (the training loss stays at 1.19), 3e-4 does not
        trainer=dataclasses.replace(profile.policy.trainer, epochs=8, lr=3e-4, batch_size=32),
    )
    dronet = train_baseline("dronet", ds, workdir / "dronet", dronet_cfg)
    return profile, {"ross2013": ross, "dronet": dronet}


@pytest.fixture(scope="module")
def closed_loop_distances(closed_loop_runs):
    """Distance flown alone (m) per controller, the same rows and seeds for each."""
    from orchardnav.controller import ConstantController
    from orchardnav.sim.env import OrchardRowEnv

    profile, runs = closed_loop_runs
    env = OrchardRowEnv(sim_config=profile.sim)
    seeds = [9000 + i for i in range(CLOSED_LOOP_FLIGHTS)]

    def distances(agent) -> np.ndarray:
        return fly_training_rows_alone(env, agent, profile, seeds)

    out = {"zero": distances(ConstantController(0.0))}
    out.update({name: distances(load_controller(run)) for name, run in runs.items()})
    env.close()
    return out


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:no validation set")
@pytest.mark.parametrize("name", ["ross2013", "dronet"])
def test_trained_baseline_flies_farther_than_zero(closed_loop_distances, name) -> None:
    d = closed_loop_distances
    msg = ", ".join(f"{k} {v.round(1)}" for k, v in d.items())
    print(msg)
    assert d[name].mean() > d["zero"].mean(), msg
