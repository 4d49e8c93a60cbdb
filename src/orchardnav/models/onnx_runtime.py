"""An exported controller (``orchardnav export``) flown through onnxruntime, as a `Controller`.

The ONNX file holds the whole controller from the camera frame to the command
(`orchardnav.models.onnx_graph`), so every path that flies a run folder flies the file too
(`orchardnav.models.registry.load_controller` takes either). Its metadata (`META_PREFIX` keys)
name the model it came from, the frame size and the precision.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM

META_PREFIX = "orchardnav."
"""Prefix of the metadata keys an exported file carries (``orchardnav.model``, …)."""
SUFFIX = ".onnx"


def is_onnx_file(path: str | Path) -> bool:
    """True for a path naming an ONNX file (by its suffix)."""
    return Path(path).suffix.lower() == SUFFIX


def read_metadata(session: Any) -> dict[str, Any]:
    """The ``orchardnav.*`` metadata of a loaded session, values decoded from JSON."""
    props = session.get_modelmeta().custom_metadata_map
    return {k[len(META_PREFIX):]: json.loads(v) for k, v in props.items() if k.startswith(META_PREFIX)}


class OnnxController:
    """An exported controller behind the `Controller` protocol.

    Args:
        path: the ``.onnx`` file.
        threads: onnxruntime intra-op threads (1: as the flights' workers run).
        providers: onnxruntime execution providers, best first (default: the CPU's).
    """

    def __init__(self, path: str | Path, threads: int = 1, providers: list[str] | None = None) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise OrchardNavError(f"{self.path}: no such ONNX file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(self.path), opts,
                                                providers=providers or ["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own types for a broken file
            raise OrchardNavError(f"{self.path}: not a loadable ONNX model ({exc})") from exc
        self.meta = read_metadata(self.session)
        if "model" not in self.meta:
            raise OrchardNavError(f"{self.path}: not exported by `orchardnav export` (no {META_PREFIX}model)")
        self.inputs = [i.name for i in self.session.get_inputs()]
        self.frame_shape = tuple(self.session.get_inputs()[0].shape)
        self.threads = threads

    def reset(self) -> None:
        """No memory between ticks: nothing to forget."""

    def check_frame(self, image: np.ndarray) -> np.ndarray:
        """The frame as the graph takes it; a frame of another size or type is refused."""
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.shape != self.frame_shape:
            h, w, _ = self.frame_shape
            raise OrchardNavError(
                f"{self.path} takes uint8 {h}×{w}×3 frames (exported for that camera), got "
                f"{image.dtype} {'×'.join(map(str, image.shape))}; export again with --frame-size")
        return np.ascontiguousarray(image)

    def feed(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The session's inputs for one observation."""
        feed = {self.inputs[0]: self.check_frame(obs[OBS_IMAGE])}
        if len(self.inputs) > 1:
            state = np.asarray(obs[OBS_STATE], dtype=np.float32).reshape(STATE_DIM)
            feed[self.inputs[1]] = state
        return feed

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """The command for this tick, in [-1, 1]."""
        return float(self.session.run(None, self.feed(obs))[0].reshape(-1)[0])


def load_onnx_controller(path: str | Path, device: str = "cpu") -> OnnxController:
    """`OnnxController` of ``path``; ``device`` ``cuda`` asks for the CUDA provider first."""
    providers = ["CUDAExecutionProvider", "CPUExecutionProvider"] if device.startswith("cuda") else None
    return OnnxController(path, providers=providers)
