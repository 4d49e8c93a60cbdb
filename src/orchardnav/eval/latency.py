"""Processing time of a controller per frame (paper, Sec. 4.2, its processing-time table): frame → command.

The paper times each controller on the drone's computer from the camera's image to the yaw-rate
command, preprocessing (resize, features) included. `controller_latency` does the same here:
``select_action`` on a camera-sized frame, batch 1, a fresh random frame every call so nothing
is cached, after a few warm-up calls. The numbers are this machine's, not the Jetson's: compare
controllers with each other on one machine, not with the paper's milliseconds.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from orchardnav.controller import Controller
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models.onnx_runtime import OnnxController
from orchardnav.models.registry import load_controller


def controller_backend(controller: Controller) -> str:
    """``"onnxruntime"`` for an exported file, ``"torch"`` when a network does the work, else
    ``"numpy"``.

    A controller is torch when it is an ``nn.Module`` or holds one with trainable parameters as
    an attribute (`DroNetController.model`). The ross2013 controller holds a module of buffers
    only (its ridge fit) and computes its features in numpy, so it, like a constant, is numpy.
    """
    if isinstance(controller, OnnxController):
        return "onnxruntime"
    if isinstance(controller, nn.Module):
        return "torch"
    for value in vars(controller).values():
        if isinstance(value, nn.Module) and any(True for _ in value.parameters()):
            return "torch"
    return "numpy"


def controller_latency(
    controller: Controller,
    frame_hw: tuple[int, int] = (480, 640),
    iterations: int = 200,
    warmup: int = 20,
    threads: int | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Time ``controller.select_action`` from a camera frame to the command.

    Each call gets a new seeded random uint8 frame and state (drawn outside the timed span);
    the timer (``time.perf_counter``) spans the call alone, so preprocessing counts. A command
    returned as a float has left the device, so GPU work is included without an explicit sync.

    Args:
        controller: any `Controller`; `reset` is called once before the warm-up.
        frame_hw: frame size (height, width), px; the default is the camera's 480 × 640.
        iterations: timed calls, ≥ 1.
        warmup: untimed calls first (allocators, caches, lazy initialisation), ≥ 0.
        threads: torch intra-op threads while timing (restored after); None keeps the current.
        seed: seed of the frames and states.

    Returns:
        ``{"mean_ms", "std_ms" (ddof 1), "median_ms", "p99_ms", "iterations", "threads" (torch
        threads in effect), "frame": [H, W], "backend": "torch" | "numpy"}``, plain numbers.
    """
    h, w = (int(v) for v in frame_hw)
    if h < 1 or w < 1:
        raise ValueError(f"frame_hw must be positive (height, width), got {frame_hw}")
    if iterations < 1:
        raise ValueError(f"iterations must be ≥ 1, got {iterations}")
    if warmup < 0:
        raise ValueError(f"warmup must be ≥ 0, got {warmup}")
    if threads is not None and threads < 1:
        raise ValueError(f"threads must be ≥ 1 or None, got {threads}")
    rng = np.random.default_rng(seed)

    def obs() -> dict[str, np.ndarray]:
        return {
            OBS_IMAGE: rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            OBS_STATE: rng.normal(0.0, 0.1, STATE_DIM).astype(np.float32),
        }

    previous = torch.get_num_threads()
    times = np.empty(iterations, np.float64)
    try:
        if threads is not None:
            torch.set_num_threads(threads)
        in_effect = torch.get_num_threads()
        controller.reset()
        for _ in range(warmup):
            controller.select_action(obs())
        for i in range(iterations):
            o = obs()
            start = time.perf_counter()
            controller.select_action(o)
            times[i] = time.perf_counter() - start
    finally:
        torch.set_num_threads(previous)
    ms = 1e3 * times
    return {
        "mean_ms": float(ms.mean()),
        "std_ms": float(ms.std(ddof=1)) if iterations > 1 else 0.0,
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "iterations": iterations,
        "threads": in_effect,
        "frame": [h, w],
        "backend": controller_backend(controller),
    }


def run_latency(run_dir: str | Path, device: str = "cpu", **kw: Any) -> dict[str, Any]:
    """`controller_latency` of the controller a training run's folder holds.

    Args:
        run_dir: a run folder (`orchardnav.models.registry.load_controller` reads it).
        device: where its network runs (``"cpu"``, ``"cuda"``, …; ross2013 ignores it).
        **kw: `controller_latency`'s keyword arguments.

    Returns:
        `controller_latency`'s result with ``"run"`` (the folder) and ``"device"`` added.
    """
    result = controller_latency(load_controller(run_dir, device=device), **kw)
    return {**result, "run": str(run_dir), "device": device}
