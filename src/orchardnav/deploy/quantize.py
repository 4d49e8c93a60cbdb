"""`quantize_int8`: an fp32 export → static QDQ int8, calibrated on recorded frames, with its
command error; `closed_loop_check`: both files fly the same flights, distance before failure
compared.

Only the network's Conv, MatMul and Gemm nodes are quantised (weights per channel, int8
activations, S8S8 in QDQ form, onnxruntime's recommended first choice on x86): the resize and
normalisation stay in float, so the frame is read as in fp32.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.eval.metrics import distance_before_failure
from orchardnav.eval.rollout import FlightSpec, RolloutConfig, run_flights
from orchardnav.models.onnx_export import commands_of, write_metadata
from orchardnav.models.onnx_runtime import OnnxController
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

QUANTIZED_OPS = ("Conv", "MatMul", "Gemm")
"""Node types `quantize_int8` quantises."""
CLOSED_LOOP_TOLERANCE = 0.10
"""int8's mean distance before failure may fall short of fp32's by at most this fraction."""


class _Frames:
    """onnxruntime's calibration reader over (frames, states)."""

    def __init__(self, inputs: list[str], frames: np.ndarray, states: np.ndarray) -> None:
        self._feeds = iter([{inputs[0]: f, **({inputs[1]: s} if len(inputs) > 1 else {})}
                            for f, s in zip(frames, states, strict=True)])

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._feeds, None)


def quantize_int8(
    fp32: str | Path,
    out: str | Path,
    calibration: tuple[np.ndarray, np.ndarray],
    held_out: tuple[np.ndarray, np.ndarray],
) -> dict[str, Any]:
    """Quantise the fp32 export ``fp32`` into ``out`` (replaced only on success).

    Args:
        fp32: an ``orchardnav export`` file.
        out: the int8 ``.onnx`` to write.
        calibration: (frames (N, H, W, 3) uint8, states (N, 6)) whose activations set the ranges.
        held_out: other ticks, on which the command error is measured.

    Returns:
        ``{"path", "precision": "int8", "calibration_frames", "command_error": {"frames",
        "mean_abs", "max_abs"}}`` (int8 against fp32 on ``held_out``).
    """
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    source = OnnxController(fp32)
    out = Path(out)
    if out.suffix.lower() != ".onnx":
        raise OrchardNavError(f"{out}: the int8 file's name must end in .onnx")
    frames, states = calibration
    if not len(frames):
        raise OrchardNavError("int8 calibration needs at least one frame")
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        with tempfile.TemporaryDirectory() as scratch:
            pre = Path(scratch) / "pre.onnx"
            quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
            quantize_static(str(pre), str(tmp), _Frames(source.inputs, frames, states),
                            quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QInt8, weight_type=QuantType.QInt8,
                            op_types_to_quantize=list(QUANTIZED_OPS),
                            calibrate_method=CalibrationMethod.MinMax)
        write_metadata(tmp, {**source.meta, "precision": "int8", "fp32": str(Path(fp32).resolve())})
        error = np.abs(commands_of(OnnxController(tmp), *held_out) - commands_of(source, *held_out))
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return {"path": str(out), "precision": "int8", "calibration_frames": len(frames),
            "command_error": {"frames": len(error), "mean_abs": float(error.mean()),
                              "max_abs": float(error.max())}}


def closed_loop_check(
    fp32: str | Path,
    int8: str | Path,
    out_dir: str | Path,
    flights: int = 4,
    rows: tuple[int, ...] = (6, 7),
    conditions: FlightConditions | None = None,
    seed: int = 0,
    workers: int | None = None,
) -> dict[str, Any]:
    """Fly ``flights`` flights with each file under the simulated pilot's watch, the same rows,
    conditions and seeds, and compare the mean distance before a failure.

    The simulated camera is set to the files' frame size. ``passed``: int8's mean is at least
    (1 − `CLOSED_LOOP_TOLERANCE`) × fp32's.

    Returns:
        ``{"flights", "fp32": {"distances_m", "mean_m"}, "int8": {…}, "ratio", "passed"}``.
    """
    if flights < 1:
        raise OrchardNavError(f"flights must be ≥ 1, got {flights}")
    h, w = OnnxController(fp32).frame_shape[:2]
    cfg = RolloutConfig(sim=SimConfig(image_width=w, image_height=h), record=False)
    base = conditions or FlightConditions()
    result: dict[str, Any] = {"flights": flights}
    for name, path in (("fp32", fp32), ("int8", int8)):
        specs = [FlightSpec(key=f"check-{i}", mode="shared", controller=str(Path(path).resolve()),
                            controller_name=f"onnx-{name}", seed=seed + i,
                            conditions=base.replace(row=rows[i % len(rows)]))
                 for i in range(flights)]
        done = run_flights(specs, cfg, Path(out_dir) / name, workers=workers, progress=False,
                           desc=f"closed-loop check, {name}")
        distances = [distance_before_failure(r.metrics) for r in done]
        result[name] = {"distances_m": distances, "mean_m": float(np.mean(distances))}
    ratio = result["int8"]["mean_m"] / max(result["fp32"]["mean_m"], 1e-9)
    result.update(ratio=ratio, passed=bool(ratio >= 1.0 - CLOSED_LOOP_TOLERANCE))
    (Path(out_dir) / "closed_loop.json").write_text(json.dumps(result, indent=1))
    return result
