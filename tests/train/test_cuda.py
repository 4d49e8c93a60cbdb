"""The GPU tier: training, mixed precision and inference on CUDA, and rendering on the GPU.

Every test here is skipped without a CUDA device; ``scripts/gpu_check.sh`` runs them where
there is one. The CPU suite covers the same code paths on the CPU.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from train_helpers import bar_frame, fast_trainer, tiny_policy_cfg, tiny_vae_cfg

from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models.dronet import DroNetConfig
from orchardnav.models.registry import load_controller, load_model
from orchardnav.train.dronet import DroNetTrainConfig
from orchardnav.train.registry import train_baseline
from orchardnav.train.trainer import amp_dtype, resolve_device
from orchardnav.train.vae import train_vae

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def _obs(pos: float, seed: int = 0) -> dict[str, np.ndarray]:
    state = np.zeros(STATE_DIM, np.float32)
    state[5] = 1.8
    return {OBS_IMAGE: bar_frame(pos, np.random.default_rng(seed)), OBS_STATE: state}


def _losses(run) -> list[float]:
    return [json.loads(line)["train_loss"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_auto_picks_cuda_and_a_half_precision():
    dev = resolve_device("auto")
    assert dev.type == "cuda"
    assert amp_dtype(dev, "auto") in (torch.bfloat16, torch.float16)


@pytest.mark.parametrize("amp", ["off", "bf16", "fp16"])
def test_vae_trains_on_cuda_in_each_precision(tiny_dataset, tmp_path, amp):
    if amp == "bf16" and not torch.cuda.is_bf16_supported():
        pytest.skip("this GPU has no bfloat16")
    run = train_vae(tiny_dataset, tmp_path / amp, tiny_vae_cfg(device="cuda", amp=amp, epochs=2))
    losses = _losses(run)
    assert len(losses) == 2 and all(math.isfinite(v) for v in losses)
    vae = load_model(run, "vae")  # the checkpoint loads on the CPU
    assert next(vae.parameters()).device.type == "cpu"
    assert all(torch.isfinite(p).all() for p in vae.parameters())


def test_cuda_and_cpu_fits_agree_in_float32(tiny_dataset, tmp_path):
    """Same seed, same data, float32: the first epoch's loss agrees to a loose tolerance
    (cuDNN's kernels sum in another order)."""
    gpu = _losses(train_vae(tiny_dataset, tmp_path / "gpu", tiny_vae_cfg(device="cuda", amp="off", epochs=1)))
    cpu = _losses(train_vae(tiny_dataset, tmp_path / "cpu", tiny_vae_cfg(device="cpu", amp="off", epochs=1)))
    assert gpu[0] == pytest.approx(cpu[0], rel=0.02)


def test_policy_and_dronet_train_on_cuda_and_fly_on_either_device(vae_run, tiny_dataset, tmp_path):
    from orchardnav.train.policy import train_policy

    policy = train_policy(vae_run, tiny_dataset, tmp_path / "pol", tiny_policy_cfg(device="cuda"))
    dronet = train_baseline("dronet", tiny_dataset, tmp_path / "dronet", DroNetTrainConfig(
        model=DroNetConfig(image_size=32, widths=(4, 8, 8)),
        trainer=fast_trainer(device="cuda", epochs=2, max_steps_per_epoch=2), frame_size=32))
    for run in (policy, dronet):
        on_cpu, on_gpu = load_controller(run, device="cpu"), load_controller(run, device="cuda")
        for k, pos in enumerate((0.2, 0.5, 0.8)):
            a, b = on_cpu.select_action(_obs(pos, k)), on_gpu.select_action(_obs(pos, k))
            assert -1.0 <= b <= 1.0
            assert b == pytest.approx(a, abs=1e-3)


def test_rendering_runs_on_the_gpu():
    """MuJoCo's EGL context is the GPU's, and a flight renders frames there."""
    from OpenGL import GL

    from orchardnav.sim import OrchardSim, SimConfig
    from orchardnav.sim.gl import selected
    from orchardnav.world import make_orchard

    assert selected().backend == "egl"
    sim = OrchardSim(make_orchard("mixed", seed=0), SimConfig())
    try:
        sim.reset(3, np.random.default_rng(0))
        frames = []
        for _ in range(5):
            sim.step(0.0)
            frames.append(sim.render())
        renderer = GL.glGetString(GL.GL_RENDERER).decode()
    finally:
        sim.close()
    assert "llvmpipe" not in renderer.lower() and "softpipe" not in renderer.lower(), renderer
    assert frames[-1].shape == (128, 128, 3) and frames[-1].std() > 5
