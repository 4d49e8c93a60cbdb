"""Processing time per frame of each controller on each backend (`orchardnav bench latency`).

Without run folders the controllers are built at the paper's sizes with fresh weights (the time
does not depend on the weights): the VAE controller (128 px VAE, latent 256, MLP 2 × 256),
DroNet (ResNet-8 on 128 px RGB) and ross2013 (its features on 128 px). The paper's figures
(Jetson Xavier NX, TensorRT) are given beside them, with the orderings it reports.
"""

from __future__ import annotations

import os
import platform
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from orchardnav.config import to_dict
from orchardnav.deploy.latency import backend_latency
from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
from orchardnav.models.dronet import DroNet, DroNetConfig
from orchardnav.models.features import Ross2013FeatureConfig
from orchardnav.models.onnx_export import CAMERA_HW
from orchardnav.models.ross2013 import Ross2013Config, Ross2013Model
from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

PAPER_MS = {"vae": 2.85, "dronet": 2.43, "ross2013": 34.10}
"""The paper's mean processing times per frame, ms (Jetson Xavier NX, TensorRT)."""
CONTROLLERS = ("vae", "dronet", "ross2013", "ross2013_flow")
"""``ross2013_flow``: the baseline with the optical flow the paper's feature set has, which the
project's ross2013 leaves out (`Ross2013FeatureConfig.flow`): the paper's slow baseline."""


def paper_sized_runs(root: Path) -> dict[str, Path]:
    """Run folders of the controllers (`CONTROLLERS`) at the paper's sizes, fresh weights (seed 0)."""
    torch.manual_seed(0)
    flow = Ross2013Config(features=Ross2013FeatureConfig(flow=True))
    made = {"vae": ("vae_controller", VAEController(VAEControllerConfig()), VAEControllerConfig(), {}),
            "dronet": ("dronet", DroNet(DroNetConfig()).eval(), DroNetConfig(), {"frame_size": 128}),
            "ross2013": ("ross2013", Ross2013Model(), Ross2013Model().cfg, {}),
            "ross2013_flow": ("ross2013", Ross2013Model(flow), flow, {})}
    runs = {}
    for key, (name, model, cfg, extra) in made.items():
        run = root / key
        run.mkdir(parents=True)
        save_weights(model, run / "model.safetensors", name)
        write_run_config(run, RunConfig(name, to_dict(cfg), extra=extra))
        runs[key] = run
    return runs


def _best_median(entries: Mapping[str, Mapping[str, Any]]) -> float:
    return min(e["median_ms"] for by_threads in entries.values() for e in by_threads.values())


def bench_latency(
    runs: Mapping[str, str | Path] | None = None,
    frame_hw: tuple[int, int] = CAMERA_HW,
    iterations: int = 200,
    warmup: int = 20,
    threads: Sequence[int] = (1, 2),
    int8: bool = True,
    monitor: str | Path | None = None,
) -> dict[str, Any]:
    """``{"controllers": name → backend → threads_N → entry, "monitor": threads_N → entry,
    "paper_ms", "orderings", "frame_hw", "machine"}``; ``runs`` (name → run folder) replaces the
    paper-sized ones, ``monitor`` (a risk monitor's run folder) the paper-sized monitor (the
    paper's VAE and policy, 4096 reference latents), timed in torch from the frame to its score:
    what the onboard loop adds to each tick beside the controller.

    ``orderings``: each controller's best median over backends and threads, ms; whether the VAE
    controller's is within the paper's 2.85 ms; each other controller's over the VAE's (the
    paper: ross2013 ≈ 12×, DroNet ≈ 0.85×; ross2013_flow is the paper's feature set)."""
    unknown = set(runs or {}) - set(CONTROLLERS)
    if unknown:
        raise OrchardNavError(f"unknown controllers {sorted(unknown)}; expected some of {list(CONTROLLERS)}")
    with tempfile.TemporaryDirectory() as scratch:
        chosen = dict(runs) if runs else paper_sized_runs(Path(scratch) / "runs")
        controllers = {name: backend_latency(run, Path(scratch) / "onnx" / name, frame_hw, iterations,
                                             warmup, threads, int8)
                       for name, run in chosen.items()}
    best = {name: _best_median(entries) for name, entries in controllers.items()}
    watch = monitor_latency(monitor, frame_hw, iterations, warmup, threads)
    orderings: dict[str, Any] = {"best_median_ms": best,
                                 "monitor_median_ms": min(e["median_ms"] for e in watch.values())}
    if "vae" in best:
        orderings["vae_within_paper_ms"] = best["vae"] <= PAPER_MS["vae"]
        for other in set(best) - {"vae"}:
            orderings[f"{other}_over_vae"] = best[other] / best["vae"]
    return {"controllers": controllers, "monitor": watch, "paper_ms": PAPER_MS, "orderings": orderings,
            "frame_hw": list(frame_hw), "machine": f"{platform.machine()}, {os.cpu_count()} cores"}


class _Scored:
    """A risk monitor as a `Controller` for `controller_latency`: its score is the "command"."""

    def __init__(self, monitor: Any) -> None:
        self.monitor = monitor

    def reset(self) -> None:
        """A new flight (the ``turn`` score's yaw rates)."""
        self.monitor.reset()

    def select_action(self, obs: Mapping[str, Any]) -> float:
        return self.monitor.score(obs)


def monitor_latency(monitor: str | Path | None, frame_hw: tuple[int, int], iterations: int,
                    warmup: int, threads: Sequence[int]) -> dict[str, Any]:
    """A risk monitor's time per frame in torch, ``{"threads_N": entry}`` (`controller_latency`);
    None: the paper-sized monitor with fresh weights (seed 0)."""
    from orchardnav.eval.latency import controller_latency
    from orchardnav.models.monitor import RiskMonitor, load_monitor

    torch.manual_seed(0)
    mon = load_monitor(monitor) if monitor is not None else RiskMonitor()
    return {f"threads_{n}": controller_latency(_Scored(mon), frame_hw, iterations, warmup, threads=n)
            for n in threads}
