"""Processing time of a controller on every backend it runs on: torch (or numpy), onnxruntime
fp32 and onnxruntime int8, at several thread counts, from a camera-sized frame to the command.

Each entry is `orchardnav.eval.latency.controller_latency` (batch 1, a fresh frame every call,
preprocessing included, after warm-up). onnxruntime's threads are its session's intra-op
threads; torch's are ``torch.set_num_threads``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from orchardnav.deploy.quantize import quantize_int8
from orchardnav.errors import OrchardNavError
from orchardnav.eval.latency import controller_backend, controller_latency
from orchardnav.models.onnx_export import CAMERA_HW, export_onnx, exportable, random_ticks
from orchardnav.models.onnx_runtime import OnnxController
from orchardnav.models.registry import load_controller

ONNX = "onnxruntime"
ONNX_INT8 = "onnxruntime_int8"


def backend_latency(
    run_dir: str | Path,
    workdir: str | Path,
    frame_hw: tuple[int, int] = CAMERA_HW,
    iterations: int = 200,
    warmup: int = 20,
    threads: Sequence[int] = (1, 2),
    int8: bool = True,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Time the controller of ``run_dir`` on each backend it has.

    Args:
        run_dir: a controller's run folder.
        workdir: where the exported files go (``<workdir>/fp32.onnx``, ``int8.onnx``).
        frame_hw: camera frame (height, width), px.
        iterations, warmup: timed and untimed calls per entry.
        threads: thread counts to time at.
        int8: also quantise (calibrated on 32 seeded random frames) and time int8.

    Returns:
        backend (``torch`` or ``numpy``, ``onnxruntime``, ``onnxruntime_int8``) → ``threads_N``
        → `controller_latency`'s entry. A controller with no ONNX form (ross2013) has its
        Python backend only.
    """
    if not threads or min(threads) < 1:
        raise OrchardNavError(f"threads must be one or more counts ≥ 1, got {list(threads)}")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    controller = load_controller(run_dir)
    timing = {"frame_hw": frame_hw, "iterations": iterations, "warmup": warmup}
    out = {controller_backend(controller): {
        f"threads_{n}": controller_latency(controller, threads=n, **timing) for n in threads}}
    if not exportable(controller):
        return out
    files = {ONNX: workdir / "fp32.onnx"}
    export_onnx(run_dir, files[ONNX], frame_hw=frame_hw)
    if int8:
        files[ONNX_INT8] = workdir / "int8.onnx"
        quantize_int8(files[ONNX], files[ONNX_INT8], random_ticks(32, frame_hw, seed=1),
                      random_ticks(8, frame_hw, seed=2))
    for backend, path in files.items():
        out[backend] = {f"threads_{n}": {**controller_latency(OnnxController(path, threads=n), **timing),
                                         "threads": n, "backend": backend} for n in threads}
    return out
