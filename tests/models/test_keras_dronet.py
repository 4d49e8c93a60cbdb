"""baseline2 (pre-trained): the original DroNet Keras weights in the torch ResNet-8.

The reference output comes from the Keras layers' maths run in numpy straight from the HDF5
file and the model's JSON (no TensorFlow). The weights are not part of orchardnav: the test
reads them from ``../shared/pretrained/dronet/`` next to the repository, or from
``$ORCHARDNAV_DRONET_WEIGHTS``, and skips when they are absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from orchardnav.errors import OrchardNavError
from orchardnav.models.dronet import PRETRAINED_CONFIG, DroNetConfig
from orchardnav.models.keras_dronet import (
    WEIGHTS_ENV,
    keras_reference_forward,
    load_keras_dronet,
    read_keras_weights,
)

DEFAULT_WEIGHTS = Path(__file__).parents[2].parent / "shared/pretrained/dronet/model_weights.h5"
WEIGHTS = Path(os.environ.get(WEIGHTS_ENV, DEFAULT_WEIGHTS))
STRUCT = WEIGHTS.with_name("model_struct.json")

needs_weights = pytest.mark.skipif(
    not (WEIGHTS.is_file() and STRUCT.is_file()),
    reason=f"DroNet Keras weights/model JSON not found at {WEIGHTS} (set ${WEIGHTS_ENV})",
)


def _fixed_input() -> np.ndarray:
    """(2, 200, 200, 1) in [0, 1]: a seeded smooth scene and a ramp with bars."""
    rng = np.random.default_rng(0)
    noise = rng.random((200, 200))
    for _ in range(3):  # cheap smoothing, no scipy needed
        noise = (noise + np.roll(noise, 1, 0) + np.roll(noise, 1, 1) + np.roll(noise, 2, 1)) / 4
    yy, xx = np.mgrid[0:200, 0:200] / 199.0
    bars = 0.5 * xx + 0.4 * ((xx * 7).astype(int) % 2)
    return np.stack([noise, np.clip(bars + 0.1 * yy, 0, 1)])[..., None].astype(np.float32)


@needs_weights
def test_converted_network_reproduces_the_keras_outputs() -> None:
    model = load_keras_dronet(WEIGHTS)
    assert not model.training
    x = _fixed_input()
    ref = keras_reference_forward(STRUCT, WEIGHTS, x)
    with torch.no_grad():
        out = model(torch.from_numpy(x).permute(0, 3, 1, 2))  # NHWC → NCHW
    steer_ref = ref["dense_1"].reshape(-1)  # output_layers: dense_1 (steering), activation_8
    coll_ref = ref["activation_8"].reshape(-1)
    np.testing.assert_allclose(out.steering.numpy(), steer_ref, atol=1e-4, rtol=0)
    np.testing.assert_allclose(out.collision.numpy(), coll_ref, atol=1e-4, rtol=0)
    assert abs(steer_ref[0] - steer_ref[1]) > 1e-3  # the inputs are told apart


@needs_weights
def test_reader_lists_the_dronet_layers() -> None:
    weights = read_keras_weights(WEIGHTS)
    assert weights["conv2d_1"][0].shape == (5, 5, 1, 32)
    assert weights["dense_1"][0].shape == (6272, 1)
    assert len(weights["batch_normalization_6"]) == 4


@needs_weights
def test_loading_without_the_collision_head() -> None:
    cfg = DroNetConfig(
        in_channels=1,
        image_size=200,
        steering_tanh=False,
        collision_head=False,
        input_mode="dronet_gray",
    )
    a, b = load_keras_dronet(WEIGHTS, cfg), load_keras_dronet(WEIGHTS, PRETRAINED_CONFIG)
    x = torch.from_numpy(_fixed_input()).permute(0, 3, 1, 2)
    with torch.no_grad():
        torch.testing.assert_close(a(x).steering, b(x).steering)


def test_missing_file_is_a_project_error(tmp_path: Path) -> None:
    with pytest.raises(OrchardNavError, match="not found"):
        load_keras_dronet(tmp_path / "nope.h5")


def test_broken_file_is_a_project_error(tmp_path: Path) -> None:
    bad = tmp_path / "broken.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 64)
    with pytest.raises(OrchardNavError, match="not a readable"):
        load_keras_dronet(bad)


def test_foreign_hdf5_is_a_project_error(tmp_path: Path) -> None:
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.attrs["layer_names"] = [b"conv2d_1"]
        g = f.create_group("conv2d_1")
        g.attrs["weight_names"] = [b"conv2d_1/kernel:0", b"conv2d_1/bias:0"]
        g.create_dataset("conv2d_1/kernel:0", data=np.zeros((3, 3, 1, 8), np.float32))
        g.create_dataset("conv2d_1/bias:0", data=np.zeros(8, np.float32))
    with pytest.raises(OrchardNavError, match="conv2d_1"):
        load_keras_dronet(path)
