"""The original DroNet Keras weights: an HDF5 reader, the conversion into `DroNet`, and a numpy
reference that evaluates the Keras model's layers from its JSON description.

The weights (``model_weights.h5``, Keras 2.0.2, TensorFlow backend, MIT licence) are not part
of orchardnav: the user gives their path. Conversion facts:

- Conv2D kernels are stored (kh, kw, in, out) and TensorFlow's conv is a cross-correlation, as
  torch's is: the torch weight is the kernel transposed to (out, in, kh, kw), not flipped.
- BatchNormalization stores gamma, beta, moving_mean, moving_variance with ε = 1e-3.
- ``Flatten`` of a channels-last (7, 7, 128) map orders features (h, w, c); torch flattens
  (c, h, w). The dense kernels (6272, 1) are permuted once at load time.
- The steering head is ``dense_1`` (linear), the collision head ``dense_2`` + sigmoid.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from orchardnav.errors import OrchardNavError
from orchardnav.models.dronet import PRETRAINED_CONFIG, DroNet, DroNetConfig, keras_same_padding

WEIGHTS_ENV = "ORCHARDNAV_DRONET_WEIGHTS"
"""Environment variable that may name the HDF5 weights file (tests, CLI default)."""

# Keras layer name → the torch module that receives its weights.
CONV_LAYERS: dict[str, str] = {
    "conv2d_1": "stem",
    "conv2d_2": "block1.conv1",
    "conv2d_3": "block1.conv2",
    "conv2d_4": "block1.skip",
    "conv2d_5": "block2.conv1",
    "conv2d_6": "block2.conv2",
    "conv2d_7": "block2.skip",
    "conv2d_8": "block3.conv1",
    "conv2d_9": "block3.conv2",
    "conv2d_10": "block3.skip",
}
BN_LAYERS: dict[str, str] = {
    "batch_normalization_1": "block1.bn1",
    "batch_normalization_2": "block1.bn2",
    "batch_normalization_3": "block2.bn1",
    "batch_normalization_4": "block2.bn2",
    "batch_normalization_5": "block3.bn1",
    "batch_normalization_6": "block3.bn2",
}
DENSE_LAYERS: dict[str, str] = {"dense_1": "steering", "dense_2": "collision"}


def read_keras_weights(path: str | Path) -> dict[str, list[np.ndarray]]:
    """Every layer's weights of a Keras HDF5 file, in the order Keras lists them.

    Reads both ``model.save_weights`` files (layers at the root) and ``model.save`` files
    (layers under ``model_weights``).

    Args:
        path: the ``.h5`` file.

    Returns:
        layer name → arrays (e.g. Conv2D: [kernel (kh, kw, in, out), bias (out,)]);
        layers without weights are left out.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise OrchardNavError(f"{path}: DroNet weights file not found")
    try:
        with h5py.File(path, "r") as f:
            root = f.get("model_weights", f)
            names = [_text(n) for n in root.attrs.get("layer_names", list(root.keys()))]
            out: dict[str, list[np.ndarray]] = {}
            for name in names:
                group = root[name]
                weight_names = [_text(w) for w in group.attrs.get("weight_names", [])]
                if weight_names:
                    out[name] = [np.asarray(group[w]) for w in weight_names]
    except (OSError, KeyError) as exc:
        raise OrchardNavError(f"{path}: not a readable Keras HDF5 weights file ({exc})") from exc
    if not out:
        raise OrchardNavError(f"{path}: no layer weights found in this HDF5 file")
    return out


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _expect(
    weights: dict[str, list[np.ndarray]], layer: str, shapes: list[tuple[int, ...]], where: str
) -> list[np.ndarray]:
    if layer not in weights:
        raise OrchardNavError(f"{where}: layer {layer!r} missing; not the DroNet weights?")
    arrays = weights[layer]
    got = [tuple(a.shape) for a in arrays]
    if got != shapes:
        raise OrchardNavError(f"{where}: layer {layer!r} has shapes {got}, expected {shapes}")
    return arrays


def dronet_state_dict(
    weights: dict[str, list[np.ndarray]], cfg: DroNetConfig, where: str = "weights"
) -> dict[str, torch.Tensor]:
    """The `DroNet` state dict (for ``cfg``) holding the Keras weights, shapes checked."""
    model = DroNet(cfg)
    own = model.state_dict()
    state: dict[str, torch.Tensor] = {}
    for layer, mod in CONV_LAYERS.items():
        w_shape = tuple(own[f"{mod}.weight"].shape)  # (out, in, kh, kw)
        kshape = (w_shape[2], w_shape[3], w_shape[1], w_shape[0])
        kernel, bias = _expect(weights, layer, [kshape, (w_shape[0],)], where)
        state[f"{mod}.weight"] = torch.from_numpy(
            np.ascontiguousarray(kernel.transpose(3, 2, 0, 1))
        )
        state[f"{mod}.bias"] = torch.from_numpy(bias.copy())
    for layer, mod in BN_LAYERS.items():
        c = own[f"{mod}.weight"].shape[0]
        gamma, beta, mean, var = _expect(weights, layer, [(c,)] * 4, where)
        state[f"{mod}.weight"] = torch.from_numpy(gamma.copy())
        state[f"{mod}.bias"] = torch.from_numpy(beta.copy())
        state[f"{mod}.running_mean"] = torch.from_numpy(mean.copy())
        state[f"{mod}.running_var"] = torch.from_numpy(var.copy())
        state[f"{mod}.num_batches_tracked"] = torch.zeros((), dtype=torch.long)
    side, width = cfg.feature_side, cfg.widths[2]
    for layer, mod in DENSE_LAYERS.items():
        if f"{mod}.weight" not in own:
            continue
        kernel, bias = _expect(weights, layer, [(cfg.feature_dim, 1), (1,)], where)
        # Keras flattens (h, w, c); torch (c, h, w): reorder the dense kernel's rows.
        k = kernel.reshape(side, side, width, 1).transpose(3, 2, 0, 1).reshape(1, -1)
        state[f"{mod}.weight"] = torch.from_numpy(np.ascontiguousarray(k))
        state[f"{mod}.bias"] = torch.from_numpy(bias.copy())
    return state


def load_keras_dronet(path: str | Path, cfg: DroNetConfig = PRETRAINED_CONFIG) -> DroNet:
    """The original DroNet in torch, in eval mode.

    Args:
        path: DroNet's ``model_weights.h5``.
        cfg: the architecture; the original's (200×200 grayscale, both heads) by default.
            ``collision_head=False`` drops the collision weights.

    Returns:
        a `DroNet` on the CPU in eval mode.
    """
    model = DroNet(cfg)
    model.load_state_dict(dronet_state_dict(read_keras_weights(path), cfg, str(path)))
    return model.eval()


# --- numpy reference -----------------------------------------------------------------------


def conv2d_nhwc(
    x: np.ndarray, kernel: np.ndarray, bias: np.ndarray, stride: int, padding: str
) -> np.ndarray:
    """Keras Conv2D (channels last): x (N, H, W, C), kernel (kh, kw, C, O) → (N, H', W', O)."""
    kh, kw = kernel.shape[:2]
    if padding == "same":
        top, bottom = keras_same_padding(x.shape[1], kh, stride)
        left, right = keras_same_padding(x.shape[2], kw, stride)
        x = np.pad(x, ((0, 0), (top, bottom), (left, right), (0, 0)))
    elif padding != "valid":
        raise ValueError(f"unsupported padding {padding!r}")
    n, h, w, c = x.shape
    oh, ow = (h - kh) // stride + 1, (w - kw) // stride + 1
    out = np.zeros((n, oh, ow, kernel.shape[3]), dtype=np.float64)
    for i in range(kh):
        for j in range(kw):
            patch = x[
                :, i : i + stride * (oh - 1) + 1 : stride, j : j + stride * (ow - 1) + 1 : stride
            ]
            out += patch @ kernel[i, j]  # (N, oh, ow, C) @ (C, O)
    return out + bias


def max_pool_nhwc(x: np.ndarray, pool: int, stride: int, padding: str) -> np.ndarray:
    if padding != "valid":
        raise ValueError(f"unsupported pooling padding {padding!r}")
    n, h, w, c = x.shape
    oh, ow = (h - pool) // stride + 1, (w - pool) // stride + 1
    out = np.full((n, oh, ow, c), -np.inf)
    for i in range(pool):
        for j in range(pool):
            out = np.maximum(
                out,
                x[
                    :,
                    i : i + stride * (oh - 1) + 1 : stride,
                    j : j + stride * (ow - 1) + 1 : stride,
                ],
            )
    return out


_ACTIVATIONS = {
    "linear": lambda x: x,
    "relu": lambda x: np.maximum(x, 0.0),
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-x)),
    "tanh": np.tanh,
}


def keras_reference_forward(
    model_json: dict[str, Any] | str | Path,
    weights: dict[str, list[np.ndarray]] | str | Path,
    x: np.ndarray,
) -> dict[str, np.ndarray]:
    """Evaluate a Keras functional model in float64 numpy, layer by layer, inference mode.

    An independent check of the torch conversion: it follows the model JSON's graph and each
    Keras layer's own maths (channels-last convolutions with Keras padding, BN with the
    stored ε, flatten in (h, w, c) order, dropout as identity).

    Args:
        model_json: the Keras model description (``model_struct.json``), parsed or a path.
        weights: `read_keras_weights` output, or the HDF5 path.
        x: (N, H, W, C) input, float.

    Returns:
        layer name → its output, for every layer; the model's outputs are under the names in
        ``config.output_layers``.
    """
    if isinstance(model_json, str | Path):
        model_json = json.loads(Path(model_json).read_text())
    if isinstance(weights, str | Path):
        weights = read_keras_weights(weights)
    config = model_json["config"]
    values: dict[str, np.ndarray] = {}
    for layer in config["layers"]:
        cls, name, cfg = layer["class_name"], layer["name"], layer["config"]
        inbound = [n[0] for n in layer["inbound_nodes"][0]] if layer["inbound_nodes"] else []
        ins = [values[n] for n in inbound]
        w = [np.asarray(a, dtype=np.float64) for a in weights.get(name, [])]
        if cls == "InputLayer":
            y = np.asarray(x, dtype=np.float64)
        elif cls == "Conv2D":
            square = cfg["strides"][0] == cfg["strides"][1]
            if tuple(cfg.get("dilation_rate", (1, 1))) != (1, 1) or not square:
                raise ValueError(f"{name}: only square strides without dilation are supported")
            bias = w[1] if cfg.get("use_bias", True) else 0.0
            y = conv2d_nhwc(ins[0], w[0], bias, cfg["strides"][0], cfg["padding"])
            y = _ACTIVATIONS[cfg["activation"]](y)
        elif cls == "MaxPooling2D":
            y = max_pool_nhwc(ins[0], cfg["pool_size"][0], cfg["strides"][0], cfg["padding"])
        elif cls == "BatchNormalization":
            gamma, beta, mean, var = w
            y = (ins[0] - mean) / np.sqrt(var + cfg["epsilon"]) * gamma + beta
        elif cls == "Activation":
            y = _ACTIVATIONS[cfg["activation"]](ins[0])
        elif cls == "Add":
            y = np.sum(ins, axis=0)
        elif cls == "Flatten":
            y = ins[0].reshape(ins[0].shape[0], -1)  # channels-last (h, w, c) order
        elif cls == "Dropout":
            y = ins[0]  # inference
        elif cls == "Dense":
            y = ins[0] @ w[0] + (w[1] if cfg.get("use_bias", True) else 0.0)
            y = _ACTIVATIONS[cfg["activation"]](y)
        else:
            raise ValueError(f"{name}: Keras layer {cls!r} is not supported by the reference")
        values[name] = y
    return values
