"""`export_onnx`: a neural controller's run folder → one ONNX graph from the camera frame to the
command (`orchardnav.models.onnx_graph`), checked against torch.

It sits in `models`, below the flights (`orchardnav.eval.runtime` exports what a roll-out flies)
and the drone (`orchardnav.deploy`: int8, latency, the onboard loop).

ross2013 is not exported: its features are numpy and scipy (Radon transforms, structure
tensors), with no ONNX form; it flies as the Python controller of its run folder.

The file carries ``orchardnav.*`` metadata (`orchardnav.models.onnx_runtime`): the model it came
from, its run, the frame size, the inputs and the precision. Files are written aside and renamed,
so a failed export leaves nothing half-written at ``out``.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models.checkpoint import read_run_config
from orchardnav.models.dronet import DroNetController
from orchardnav.models.onnx_graph import COMMAND, DroNetGraph, VAEControllerGraph
from orchardnav.models.onnx_runtime import META_PREFIX, OnnxController
from orchardnav.models.registry import load_controller
from orchardnav.models.vae_controller import VAEController

OPSET = 18
"""ONNX opset: 18 is the first with an antialiased ``Resize``."""
CAMERA_HW = (480, 640)
"""Default frame size, (height, width) px: the paper's camera."""
QUIET_LOGGERS = ("onnx_ir", "onnxscript", "torch.onnx")
"""Loggers of the exporter held at ERROR while it runs."""
FP32_TOLERANCE = 1e-4
"""Largest |ONNX − torch| command difference an fp32 export may have on the check frames."""


def exportable(controller: Any) -> bool:
    """True for a loaded controller with an ONNX form (the VAE controller without a memory,
    DroNet)."""
    if isinstance(controller, VAEController):
        return not controller.has_memory
    return isinstance(controller, DroNetController)


def export_graph(controller: Any) -> torch.nn.Module:
    """The exported module of a loaded controller; ross2013 and others are refused."""
    if isinstance(controller, VAEController):
        if controller.has_memory:
            raise OrchardNavError(
                f"a VAE controller with a memory (history {controller.cfg.policy.history}) has no ONNX "
                "form: its graph reads one frame; fly its run folder as it is (--runtime torch)")
        return VAEControllerGraph(controller)
    if isinstance(controller, DroNetController):
        return DroNetGraph(controller)
    raise OrchardNavError(
        f"{type(controller).__name__} has no ONNX form: only the VAE controller and DroNet export "
        "(ross2013's features are numpy; fly its run folder as it is)")


def random_ticks(n: int, frame_hw: tuple[int, int], seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` seeded random frames (n, H, W, 3) uint8 and states (n, 6) float32."""
    rng = np.random.default_rng(seed)
    return (rng.integers(0, 256, (n, *frame_hw, 3), dtype=np.uint8),
            rng.normal(0.0, 0.1, (n, STATE_DIM)).astype(np.float32))


def write_metadata(path: Path, meta: dict[str, Any]) -> None:
    """Replace the ``orchardnav.*`` metadata of the ONNX file at ``path`` (values as JSON)."""
    import onnx

    model = onnx.load(str(path))
    del model.metadata_props[:]
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = META_PREFIX + key, json.dumps(value)
    onnx.save(model, str(path))


def commands_of(controller: Any, frames: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(N,) commands of ``controller`` on frames (N, H, W, 3) with states (N, 6), in order."""
    controller.reset()
    return np.array([controller.select_action({OBS_IMAGE: f, OBS_STATE: s})
                     for f, s in zip(frames, states, strict=True)])


@torch.no_grad()
def _graph_commands(graph: torch.nn.Module, frames: np.ndarray, states: np.ndarray) -> np.ndarray:
    n = len(graph.inputs)
    return np.array([float(graph(*(torch.from_numpy(f), torch.from_numpy(s))[:n])[0])
                     for f, s in zip(frames, states, strict=True)])


@contextlib.contextmanager
def _quiet_exporter() -> Iterator[None]:
    """The exporter logs each of its passes' steps (every de-duplicated initializer, every
    torchvision op it skips) and warns of its own deprecations: keep it to errors while exporting."""
    loggers = [logging.getLogger(name) for name in QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(lg.getEffectiveLevel(), logging.ERROR))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def export_onnx(
    run_dir: str | Path,
    out: str | Path,
    frame_hw: tuple[int, int] = CAMERA_HW,
    check: tuple[np.ndarray, np.ndarray] | None = None,
    controller: Any = None,
) -> dict[str, Any]:
    """Export the controller of ``run_dir`` to ``out`` and check it against torch.

    Args:
        run_dir: a VAE-controller (policy) or DroNet run folder.
        out: the ``.onnx`` file to write (replaced only when the export and its check succeed).
        frame_hw: the camera frame size the graph takes, (height, width) px.
        check: (frames (N, H, W, 3) uint8, states (N, 6)) to compare on; default 16 random ones.
        controller: ``load_controller(run_dir)`` when the caller has it already; else loaded here.

    Returns:
        ``{"path", "model", "frame_hw", "precision": "fp32", "check": {"frames",
        "max_abs_diff" (ONNX against the same graph in torch, ≤ `FP32_TOLERANCE`),
        "max_abs_diff_controller" (against the torch controller, whose uint8 resize rounds in
        fixed point: `orchardnav.models.onnx_graph`)}}``.
    """
    out = Path(out)
    if out.suffix.lower() != ".onnx":
        raise OrchardNavError(f"{out}: the exported file's name must end in .onnx")
    if not out.parent.is_dir():
        raise OrchardNavError(f"{out.parent}: no such folder for the exported file")
    h, w = (int(v) for v in frame_hw)
    if h < 8 or w < 8:
        raise OrchardNavError(f"frame size must be at least 8×8 px, got {h}×{w}")
    if controller is None:
        controller = load_controller(run_dir)
    graph = export_graph(controller).eval()
    frames, states = check if check is not None else random_ticks(16, (h, w))
    if frames.shape[1:] != (h, w, 3):
        raise OrchardNavError(f"check frames are {frames.shape[1:]}, the export takes {(h, w, 3)}")
    example = (torch.zeros(h, w, 3, dtype=torch.uint8), torch.zeros(STATE_DIM))[: len(graph.inputs)]
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        with torch.no_grad(), contextlib.redirect_stdout(io.StringIO()), _quiet_exporter():
            torch.onnx.export(graph, example, str(tmp), input_names=list(graph.inputs),
                              output_names=[COMMAND], opset_version=OPSET, dynamo=True,
                              external_data=False, verbose=False)
        meta = {"model": read_run_config(run_dir).model, "run": str(Path(run_dir).resolve()),
                "frame_hw": [h, w], "inputs": list(graph.inputs), "precision": "fp32"}
        write_metadata(tmp, meta)
        reference = _graph_commands(graph, frames, states)
        exported = commands_of(OnnxController(tmp), frames, states)
        diff = float(np.abs(exported - reference).max())
        if not diff <= FP32_TOLERANCE:
            raise OrchardNavError(f"{run_dir}: the ONNX graph differs from torch by {diff:.2e} "
                                  f"(> {FP32_TOLERANCE:g}) on the check frames")
        diff_ctrl = float(np.abs(exported - commands_of(controller, frames, states)).max())
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return {"path": str(out), **meta, "check": {"frames": len(frames), "max_abs_diff": diff,
                                                 "max_abs_diff_controller": diff_ctrl}}
