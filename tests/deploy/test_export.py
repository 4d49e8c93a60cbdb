"""ONNX export: the graph against torch, its metadata, the runtime controller and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from deploy_helpers import small_vae_run

from orchardnav.config import to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE
from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
from orchardnav.models.dronet import DroNet, DroNetConfig, PretrainedDroNetConfig
from orchardnav.models.onnx_export import FP32_TOLERANCE, export_onnx, random_ticks
from orchardnav.models.onnx_runtime import OnnxController
from orchardnav.models.registry import load_controller


def _dronet_run(path, cfg=None, name="dronet", frame_size=48):
    path.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(1)
    cfg = cfg or DroNetConfig(image_size=32, widths=(4, 8, 8))
    save_weights(DroNet(cfg).eval(), path / "model.safetensors", name)
    write_run_config(path, RunConfig(name, to_dict(cfg), extra={"frame_size": frame_size}))
    return path


def test_the_vae_controller_exports_as_one_graph_that_matches_torch(vae_export):
    run, out, report = vae_export
    assert out.is_file() and report["model"] == "vae_controller" and report["frame_hw"] == [48, 64]
    assert report["inputs"] == ["frame", "state"] and report["precision"] == "fp32"
    assert report["check"]["max_abs_diff"] <= FP32_TOLERANCE
    # against the torch controller (its uint8 resize rounds in fixed point): close, not exact
    assert report["check"]["max_abs_diff_controller"] < 0.05
    onnx_ctrl = load_controller(out)  # the registry flies a file as it flies a run
    assert isinstance(onnx_ctrl, OnnxController) and onnx_ctrl.meta["run"] == str(run.resolve())
    frames, states = random_ticks(4, (48, 64), seed=3)
    torch_ctrl = load_controller(run)
    for f, s in zip(frames, states, strict=True):
        a = onnx_ctrl.select_action({OBS_IMAGE: f, OBS_STATE: s})
        b = torch_ctrl.select_action({OBS_IMAGE: f, OBS_STATE: s})
        assert -1.0 <= a <= 1.0 and abs(a - b) < 0.05


def test_frames_at_the_networks_size_match_the_torch_controller_exactly(tmp_path):
    run = small_vae_run(tmp_path / "run")
    report = export_onnx(run, tmp_path / "at32.onnx", frame_hw=(32, 32))
    assert report["check"]["max_abs_diff_controller"] <= FP32_TOLERANCE  # no resize, nothing rounds


@pytest.mark.parametrize("cfg, name", [(None, "dronet"), (PretrainedDroNetConfig(widths=(4, 8, 8)),
                                                          "dronet-pretrained")])
def test_dronet_exports(tmp_path, cfg, name):
    run = _dronet_run(tmp_path / "run", cfg, name, frame_size=48 if cfg is None else 240)
    report = export_onnx(run, tmp_path / "d.onnx", frame_hw=(60, 80))
    assert report["inputs"] == ["frame"] and report["check"]["max_abs_diff"] <= FP32_TOLERANCE
    assert report["model"] == name


def test_a_frame_of_another_size_is_refused_by_name(vae_export):
    _, out, _ = vae_export
    ctrl = OnnxController(out)
    with pytest.raises(OrchardNavError, match=r"48×64×3 frames.*got uint8 96×96×3"):
        ctrl.select_action({OBS_IMAGE: np.zeros((96, 96, 3), np.uint8), OBS_STATE: np.zeros(6)})


def test_bad_exports_are_refused_and_write_nothing(tmp_path, vae_export):
    run, _, _ = vae_export
    with pytest.raises(OrchardNavError, match="end in .onnx"):
        export_onnx(run, tmp_path / "x.pt")
    with pytest.raises(OrchardNavError, match="no such folder"):
        export_onnx(run, tmp_path / "nowhere" / "x.onnx")
    with pytest.raises(OrchardNavError):
        export_onnx(tmp_path / "not-a-run", tmp_path / "x.onnx")
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not onnx")
    with pytest.raises(OrchardNavError, match="not a loadable ONNX model"):
        OnnxController(broken)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.onnx"]


def test_ross2013_is_not_exported(tmp_path):
    from orchardnav.models.onnx_export import export_graph
    from orchardnav.models.ross2013 import Ross2013Controller, Ross2013Model

    with pytest.raises(OrchardNavError, match="ross2013's features are numpy"):
        export_graph(Ross2013Controller(Ross2013Model()))


def test_int8_keeps_the_command_close_and_says_how_close(tmp_path, vae_export):
    from orchardnav.deploy.quantize import quantize_int8

    _, fp32, _ = vae_export
    report = quantize_int8(fp32, tmp_path / "int8.onnx", random_ticks(16, (48, 64), seed=5),
                           random_ticks(8, (48, 64), seed=6))
    assert report["precision"] == "int8" and report["calibration_frames"] == 16
    err = report["command_error"]
    assert err["frames"] == 8 and 0.0 <= err["mean_abs"] <= err["max_abs"] < 0.2
    ctrl = OnnxController(tmp_path / "int8.onnx")
    assert ctrl.meta["precision"] == "int8" and ctrl.meta["model"] == "vae_controller"
    ops = {n.op_type for n in __import__("onnx").load(str(tmp_path / "int8.onnx")).graph.node}
    assert "QuantizeLinear" in ops and "Resize" in ops  # the network quantised, the resize not
