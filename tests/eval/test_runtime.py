"""What a roll-out flies: the exported graph on onnxruntime under ``auto``, made once and again
when the weights change; torch on request or without onnxruntime; ross2013 as it is."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from orchardnav.config import to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.eval import runtime as rt
from orchardnav.eval.rollout import FlightSpec, RolloutConfig, run_flights
from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
from orchardnav.models.features import Ross2013FeatureConfig
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.ross2013 import Ross2013Config, Ross2013Model
from orchardnav.models.vae import VAEConfig
from orchardnav.models.vae_controller import VAEController, VAEControllerConfig
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

pytest.importorskip("onnxruntime")

SMALL = VAEControllerConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
                            PolicyConfig(latent_dim=8, hidden=(16, 16)))
HW = (32, 32)


def _vae_run(path, seed: int = 0):
    path.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    ctrl = VAEController(SMALL)
    with torch.no_grad():
        for p in ctrl.policy.parameters():
            p.mul_(3.0)  # a command away from 0, so that differences show
    save_weights(ctrl, path / "model.safetensors", "vae_controller")
    write_run_config(path, RunConfig("vae_controller", to_dict(SMALL)))
    return path


@pytest.fixture(scope="module")
def vae_run(tmp_path_factory):
    return _vae_run(tmp_path_factory.mktemp("runtime") / "vae")


def test_auto_exports_the_graph_once_and_again_for_newer_weights(tmp_path):
    run = str(_vae_run(tmp_path / "vae"))
    flown = rt.flown_as([run, run], "auto", HW, tmp_path / "graphs")
    graph = rt.flight_graph(run, HW, tmp_path / "graphs")
    assert flown == {run: str(graph)} and graph.is_file()
    stamp = os.stat(graph).st_mtime_ns
    assert rt.flown_as([run], "auto", HW, tmp_path / "graphs") == {run: str(graph)}
    assert os.stat(graph).st_mtime_ns == stamp  # fresh: not exported again
    weights = tmp_path / "vae" / "model.safetensors"
    os.utime(weights, ns=(stamp + 10**9, stamp + 10**9))  # a refit: newer weights
    rt.flown_as([run], "auto", HW, tmp_path / "graphs")
    assert os.stat(graph).st_mtime_ns > stamp
    other = rt.flown_as([run], "auto", (48, 64), tmp_path / "graphs")  # another camera: its own graph
    assert other == {run: str(rt.flight_graph(run, (48, 64), tmp_path / "graphs"))}
    assert not list((tmp_path / "vae").glob("*.onnx"))  # the run folder, an input, is never written


def test_torch_onnx_files_and_ross2013_fly_as_they_are(tmp_path, vae_run):
    run = str(vae_run)
    assert rt.flown_as([run], "torch", HW, tmp_path / "graphs") == {run: run}
    ross = tmp_path / "ross"
    ross.mkdir()
    cfg = Ross2013Config(features=Ross2013FeatureConfig(image_size=32))
    save_weights(Ross2013Model(cfg), ross / "model.safetensors", "ross2013")
    write_run_config(ross, RunConfig("ross2013", to_dict(cfg)))
    assert rt.flown_as([str(ross)], "auto", HW, tmp_path / "graphs") == {str(ross): str(ross)}
    assert not list(ross.glob("*.onnx"))
    file = str(rt.flight_graph(run, HW, tmp_path / "graphs"))
    assert rt.flown_as([file], "onnxruntime", HW, tmp_path / "graphs") == {file: file}


def test_without_onnxruntime_auto_flies_torch_and_onnxruntime_says_what_to_install(monkeypatch, tmp_path,
                                                                                   vae_run):
    monkeypatch.setattr(rt, "onnxruntime_installed", lambda: False)
    run = str(vae_run)
    assert rt.flown_as([run], "auto", HW, tmp_path / "graphs") == {run: run}
    with pytest.raises(OrchardNavError, match=r"orchardnav\[deploy\]"):
        rt.flown_as([run], "onnxruntime", HW, tmp_path / "graphs")


def test_a_run_folder_it_cannot_write_in_flies_torch_under_auto(monkeypatch, tmp_path):
    run = str(_vae_run(tmp_path / "vae"))

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(rt.flight_graph(run, HW, tmp_path / "graphs")))

    monkeypatch.setattr("orchardnav.models.onnx_export.export_onnx", refuse)
    with pytest.warns(UserWarning, match="flying in torch"):
        assert rt.flown_as([run], "auto", HW, tmp_path / "graphs") == {run: run}
    with pytest.raises(OrchardNavError, match="cannot export its flight graph"):
        rt.flown_as([run], "onnxruntime", HW, tmp_path / "graphs")


def test_an_unknown_runtime_is_refused():
    with pytest.raises(OrchardNavError, match="runtime must be one of"):
        RolloutConfig(runtime="tensorrt")
    with pytest.raises(OrchardNavError, match="runtime must be one of"):
        rt.flown_as([], "jax", HW, "graphs")


def test_a_flight_on_onnxruntime_flies_the_commands_torch_flies(tmp_path, vae_run):
    spec = FlightSpec(key="f", mode="alone", controller=str(vae_run), controller_name="vae",
                      conditions=FlightConditions(row=1, row_length=6.0), seed=3)
    sim = SimConfig(image_width=HW[1], image_height=HW[0])
    flights = {r: run_flights([spec], RolloutConfig(sim=sim, record=False, runtime=r), tmp_path / r,
                              workers=1, progress=False)[0] for r in ("torch", "onnxruntime")}
    assert flights["torch"].metrics["runtime"] == "torch"
    assert flights["onnxruntime"].metrics["runtime"] == "onnxruntime"
    a, b = flights["torch"].commands, flights["onnxruntime"].commands
    assert abs(a[0]) > 0.05  # a command that shows a difference
    assert np.abs(a[:30] - b[:30]).max() < 1e-4  # the first second: the same commands
