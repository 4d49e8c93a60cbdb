"""baseline2: the ResNet-8 (Keras padding, sizes, heads) and its controller."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from orchardnav.controller import Controller
from orchardnav.data.cache import resize_frame
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models.dronet import (
    PRETRAINED_CONFIG,
    DroNet,
    DroNetConfig,
    DroNetController,
    SameConv2d,
    SteeringMap,
    dronet_gray_input,
    keras_same_padding,
)
from orchardnav.models.keras_dronet import conv2d_nhwc


@pytest.mark.parametrize(
    ("size", "kernel", "stride", "pad"),
    [
        (200, 5, 2, (1, 2)),
        (128, 5, 2, (1, 2)),
        (49, 3, 2, (1, 1)),
        (16, 3, 2, (0, 1)),
        (8, 3, 2, (0, 1)),
        (49, 1, 2, (0, 0)),
        (16, 1, 2, (0, 0)),
        (7, 3, 1, (1, 1)),
    ],
)
def test_keras_same_padding(size: int, kernel: int, stride: int, pad: tuple[int, int]) -> None:
    assert keras_same_padding(size, kernel, stride) == pad


@pytest.mark.parametrize(
    ("size", "kernel", "stride"), [(16, 3, 2), (13, 3, 2), (12, 5, 2), (9, 1, 2)]
)
def test_same_conv_matches_keras_conv_maths(size: int, kernel: int, stride: int) -> None:
    torch.manual_seed(0)
    conv = SameConv2d(2, 3, kernel, stride).double()
    x = torch.randn(1, 2, size, size, dtype=torch.float64)
    k = conv.weight.detach().numpy().transpose(2, 3, 1, 0)  # (kh, kw, in, out)
    ref = conv2d_nhwc(
        x.numpy().transpose(0, 2, 3, 1), k, conv.bias.detach().numpy(), stride, "same"
    )
    out = conv(x).detach().numpy().transpose(0, 2, 3, 1)
    assert out.shape == ref.shape == (1, -(-size // stride), -(-size // stride), 3)
    np.testing.assert_allclose(out, ref, atol=1e-12)


def test_sizes_of_the_retrained_and_original_networks() -> None:
    assert DroNetConfig().feature_dim == 128 * 4 * 4
    assert PRETRAINED_CONFIG.feature_dim == 6272  # the original's dense input, 7×7×128
    net = DroNet()
    out = net.eval()(torch.rand(2, 3, 128, 128))
    assert out.steering.shape == (2,) and out.collision is None
    assert out.steering.abs().max() < 1.0  # tanh
    orig = DroNet(PRETRAINED_CONFIG).eval()
    out = orig(torch.rand(2, 1, 200, 200))
    assert out.collision is not None and out.collision.shape == (2,)
    assert torch.all((out.collision >= 0) & (out.collision <= 1))


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="in_channels"):
        DroNetConfig(in_channels=2)
    with pytest.raises(ValueError, match="input_mode"):
        DroNetConfig(in_channels=3, input_mode="dronet_gray")
    with pytest.raises(ValueError, match="dropout"):
        DroNetConfig(dropout=1.0)


def test_gray_input_is_dronets_bottom_centre_crop() -> None:
    frame = torch.zeros(1, 3, 240, 320)
    frame[..., 239, 160] = 1.0  # bottom row, centre column
    frame[..., 0, 0] = 1.0  # top-left corner: cropped away
    x = dronet_gray_input(frame, 200)
    assert x.shape == (1, 1, 200, 200)
    assert x[0, 0, 199, 100] == pytest.approx(1.0, abs=1e-6)
    assert float(x.sum()) == pytest.approx(1.0, abs=1e-5)


def test_steering_map_sign_gain_and_clip() -> None:
    s = torch.tensor([-2.0, -0.5, 0.0, 0.25, 3.0])
    np.testing.assert_allclose(SteeringMap()(s).numpy(), [-1.0, -0.5, 0.0, 0.25, 1.0])
    np.testing.assert_allclose(SteeringMap(sign=-1.0, gain=2.0)(s).numpy(), [1, 1, 0, -0.5, -1])
    with pytest.raises(ValueError, match="sign"):
        SteeringMap(sign=0.5)


def test_controller_flies_in_inference_mode() -> None:
    torch.manual_seed(1)
    net = DroNet(DroNetConfig(dropout=0.5))
    # Give batch norm running statistics that differ from a batch's own.
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
    ctrl = DroNetController(net)
    assert isinstance(ctrl, Controller)
    net.train()  # whoever held it last left it training
    rng = np.random.default_rng(0)
    obs = {
        OBS_IMAGE: (rng.random((120, 160, 3)) * 255).astype(np.uint8),
        OBS_STATE: np.zeros(STATE_DIM, np.float32),
    }
    actions = [ctrl.select_action(obs) for _ in range(3)]
    assert not net.training
    assert actions[0] == actions[1] == actions[2]  # no dropout noise
    with torch.no_grad():
        x = net.prepare(torch.from_numpy(resize_frame(obs[OBS_IMAGE], 128))[None])
        expected = float(net.eval()(x).steering[0])
    assert actions[0] == pytest.approx(expected, abs=1e-5)  # running BN statistics
    with pytest.raises(OrchardNavError, match="uint8"):
        ctrl.select_action({OBS_IMAGE: obs[OBS_IMAGE].astype(np.float32)})


def test_pretrained_controller_takes_any_frame() -> None:
    ctrl = DroNetController(DroNet(PRETRAINED_CONFIG), SteeringMap(gain=1.0))
    frame = np.full((480, 640, 3), 90, np.uint8)
    a = ctrl.select_action({OBS_IMAGE: frame, OBS_STATE: np.zeros(STATE_DIM, np.float32)})
    assert -1.0 <= a <= 1.0
