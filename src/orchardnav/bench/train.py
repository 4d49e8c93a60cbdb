"""Training throughput: VAE images/s and policy samples/s, on synthetic tensors.

Each measures the real training step (`Trainer.step` on the task's losses: forward, backward,
Adam update) after warm-up steps, so it excludes data loading and reports the compute ceiling.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import torch

from orchardnav.data.torch import Sample
from orchardnav.keys import STATE_DIM
from orchardnav.models.policy import LatentPolicy, PolicyConfig
from orchardnav.models.vae import VAE, VAEConfig
from orchardnav.models.vae_controller import VAEController
from orchardnav.train.policy import PolicyTask, PolicyTrainConfig
from orchardnav.train.trainer import Trainer, TrainerConfig, cpu_has_native_bf16
from orchardnav.train.vae import VAETask, VAETrainConfig


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_steps(trainer: Any, make_batch: Any, steps: int, warmup: int) -> float:
    task = trainer.task
    task.set_mode(True)
    for i in range(warmup + steps):
        if i == warmup:
            _sync(trainer.device)
            t0 = time.perf_counter()
        batch = task.prepare_batch(make_batch(), True, trainer.rng)
        with trainer.autocast():
            losses = task.losses(batch, True, trainer.rng)
        trainer.step(losses)
    _sync(trainer.device)
    return time.perf_counter() - t0


def bench_train(
    device: str = "auto",
    image_size: int = 128,
    vae_batch: int = 32,
    policy_batch: int = 128,
    vae_steps: int = 5,
    policy_steps: int = 50,
    warmup: int = 2,
    threads: int | None = None,
) -> dict[str, Any]:
    """VAE training images/s and policy training samples/s (latent fast path and full path).

    The VAE is timed twice: in float32 with the default memory order, and on the path training
    takes (``amp: auto``, channels_last); ``vae_speedup`` is their ratio.

    Args:
        device: auto, cpu or cuda.
        image_size: VAE input side, px (paper: 128).
        vae_batch: images per VAE step (paper: 128; smaller keeps a CPU run short).
        policy_batch: samples per policy step (paper: 128).
        vae_steps: timed VAE steps.
        policy_steps: timed policy steps (each path).
        warmup: untimed steps first.
        threads: torch CPU threads (default: torch's).

    Returns:
        A JSON-safe dict of rates and the settings that produced them.
    """
    import tempfile

    from torch.utils.data import TensorDataset


    if threads:
        torch.set_num_threads(threads)
    tcfg = TrainerConfig(device=device, progress=False, batch_size=vae_batch)
    vcfg = VAETrainConfig(model=VAEConfig(image_size=image_size), trainer=tcfg)
    images = torch.randint(0, 256, (vae_batch, 3, image_size, image_size), dtype=torch.uint8)
    dummy = TensorDataset(torch.zeros(1))
    with tempfile.TemporaryDirectory() as tmp:
        rates = {}
        # float32 in the default memory order, then the path training takes (amp, channels_last)
        for name, cfg in (("fp32", replace(tcfg, amp="off", channels_last=False)), ("chosen", tcfg)):
            torch.manual_seed(0)
            vae = VAE(vcfg.model)
            vt = Trainer(VAETask(vae, vcfg, None), cfg, dummy, None, tmp)
            rates[name] = vae_batch * vae_steps / _time_steps(vt, lambda: images, vae_steps, warmup)

        out: dict[str, Any] = {
            "device": str(vt.device),
            "device_name": torch.cuda.get_device_name(vt.device) if vt.device.type == "cuda"
            else "cpu",
            "amp": str(vt.amp_dtype).replace("torch.", "") if vt.amp_dtype else "off",
            "channels_last": vt.channels_last,
            "cpu_native_bf16": cpu_has_native_bf16(),
            "torch": str(torch.__version__),
            "threads": torch.get_num_threads(),
            "image_size": image_size,
            "vae_batch": vae_batch,
            "vae_images_per_s": round(rates["chosen"], 1),
            "vae_images_per_s_fp32": round(rates["fp32"], 1),
            "vae_speedup": round(rates["chosen"] / rates["fp32"], 2),
        }
        ptc = TrainerConfig(device=device, progress=False, batch_size=policy_batch)
        latent = vae.cfg.latent_dim
        for path in ("latents", "images"):
            pcfg = PolicyTrainConfig(trainer=ptc, precompute_latents=path == "latents")
            ctrl = VAEController.from_parts(vae, LatentPolicy(PolicyConfig(latent_dim=latent)))
            pt = Trainer(PolicyTask(ctrl, pcfg), ptc, dummy, None, tmp)
            b = policy_batch
            if path == "latents":
                lat = (torch.randn(b, 2, latent), torch.zeros(b, 2, latent),
                       torch.randn(b, STATE_DIM), torch.rand(b) * 2 - 1, torch.ones(b))
                batch_fn = lambda lat=lat: lat  # noqa: E731
                steps = policy_steps
            else:
                smp = Sample(
                    torch.randint(0, 256, (b, 3, image_size, image_size), dtype=torch.uint8),
                    torch.randn(b, STATE_DIM), torch.rand(b) * 2 - 1,
                )
                batch_fn = lambda smp=smp: smp  # noqa: E731
                steps = max(2, policy_steps // 10)
            secs = _time_steps(pt, batch_fn, steps, warmup)
            out[f"policy_{path}_samples_per_s"] = round(b * steps / secs, 1)
        out["policy_batch"] = policy_batch
    return out
