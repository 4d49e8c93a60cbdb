"""Processing time per frame: keys, units and the thread setting, never the speed itself."""

from __future__ import annotations

import pytest
import torch

from orchardnav.config import to_dict
from orchardnav.controller import ConstantController
from orchardnav.eval.latency import controller_backend, controller_latency, run_latency
from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
from orchardnav.models.dronet import DroNet, DroNetController
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.ross2013 import Ross2013Controller, Ross2013Model
from orchardnav.models.vae import VAEConfig
from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

SMALL = VAEControllerConfig(
    VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
    PolicyConfig(latent_dim=8, hidden=(16, 16)),
)
KEYS = {"mean_ms", "std_ms", "median_ms", "p99_ms", "iterations", "threads", "frame", "backend"}


def _check(r: dict, iterations: int, frame: list[int]) -> None:
    assert set(r) >= KEYS
    assert r["iterations"] == iterations and r["frame"] == frame
    assert r["mean_ms"] > 0 and r["median_ms"] > 0 and r["std_ms"] >= 0
    assert r["median_ms"] <= r["p99_ms"]


def test_a_constant_controller_is_numpy_and_timed():
    r = controller_latency(ConstantController(0.2), frame_hw=(48, 64), iterations=20, warmup=2)
    _check(r, 20, [48, 64])
    assert r["backend"] == "numpy"


def test_threads_are_set_while_timing_and_restored():
    before = torch.get_num_threads()
    r = controller_latency(ConstantController(), frame_hw=(8, 8), iterations=3, warmup=0, threads=1)
    assert r["threads"] == 1 and torch.get_num_threads() == before


def test_a_torch_controller_from_a_run_folder(tmp_path):
    torch.manual_seed(0)
    ctrl = VAEController(SMALL)
    assert controller_backend(ctrl) == "torch"
    save_weights(ctrl, tmp_path / "model.safetensors", "vae_controller")
    write_run_config(tmp_path, RunConfig("vae_controller", to_dict(SMALL)))
    r = run_latency(tmp_path, frame_hw=(60, 80), iterations=5, warmup=1, threads=1)
    _check(r, 5, [60, 80])
    assert r["backend"] == "torch" and r["run"] == str(tmp_path) and r["device"] == "cpu"


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="iterations"):
        controller_latency(ConstantController(), iterations=0)
    with pytest.raises(ValueError, match="frame_hw"):
        controller_latency(ConstantController(), frame_hw=(0, 640))
    with pytest.raises(ValueError, match="threads"):
        controller_latency(ConstantController(), threads=0)


def test_backend_of_the_baselines():
    assert controller_backend(Ross2013Controller(Ross2013Model())) == "numpy"  # buffers only
    assert controller_backend(DroNetController(DroNet())) == "torch"
