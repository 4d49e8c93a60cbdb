"""baseline2: DroNet (Loquercio et al. 2018), the ResNet-8 that maps a frame to a steering command.

Architecture (DroNet's, layer for layer, so the original Keras weights load into it; see
`orchardnav.models.keras_dronet`)::

    conv 5×5/2, 32 ─ max-pool 3×3/2 ─ block(32) ─ block(64) ─ block(128) ─ flatten ─ ReLU ─
    dropout 0.5 ─┬─ dense → steering (tanh when retrained, linear in the original)
                 └─ dense → sigmoid → collision probability (optional)

    block(c): BN ─ ReLU ─ conv 3×3/2, c ─ BN ─ ReLU ─ conv 3×3/1, c   (+ conv 1×1/2, c on the skip)

Keras' ``padding="same"`` pads ``max((ceil(n/s) − 1)·s + k − n, 0)`` in total with the extra
pixel at the bottom/right; torch pads symmetrically, which shifts the sampling grid of a
stride-2 conv whenever the total is odd (e.g. 5×5/2 on 200 px pads 1 before, 2 after).
`SameConv2d` pads exactly as Keras does. Batch norm uses Keras' ε = 1e-3.

Two set-ups (paper, Sec. 4.2):

- ``dronet`` (retrained): 128×128 RGB in [0, 1], one tanh output = our yaw-rate command.
- ``dronet-pretrained``: the original network, 200×200 grayscale in [0, 1] (DroNet's own
  preprocessing, `dronet_gray_input`), both heads; its steering output is mapped to our command
  by `DroNetController` (sign and gain documented there and in ``docs/baselines.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from orchardnav.config import from_dict
from orchardnav.data.cache import resize_frame
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE
from orchardnav.models.checkpoint import WEIGHTS_FILE, config_of, load_weights, read_run_config
from orchardnav.models.vae import resize_images

NAME = "dronet"
"""Registry name of the retrained ResNet-8 (128×128 RGB, tanh yaw-rate output)."""
PRETRAINED_NAME = "dronet-pretrained"
"""Registry name of the original network (Keras weights), optionally fine-tuned."""

BN_EPS = 1e-3
"""Keras' BatchNormalization ε (the original weights' running variance assumes it)."""

RGB = "rgb"
"""Input mode: the RGB frame resized to ``image_size``."""
GRAY = "dronet_gray"
"""Input mode: DroNet's own preprocessing (resize to 320×240, luma, bottom-centre crop)."""

DRONET_RESIZE_HW = (240, 320)
"""DroNet's perception node resizes every frame to 320×240 (W×H) before cropping."""


def keras_same_padding(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """Keras/TensorFlow ``padding="same"`` along one axis: (before, after) pixels.

    Output size is ``ceil(size / stride)``; the total padding needed is split with the
    larger half after (bottom/right).
    """
    out = -(-size // stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


class SameConv2d(nn.Conv2d):
    """``nn.Conv2d`` with Keras' ``padding="same"`` (asymmetric where Keras pads so)."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int = 1) -> None:
        super().__init__(in_ch, out_ch, kernel, stride=stride, padding=0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, C, H, W) → (B, out, ceil(H / s), ceil(W / s))."""
        k, s = self.kernel_size[0], self.stride[0]
        top, bottom = keras_same_padding(x.shape[-2], k, s)
        left, right = keras_same_padding(x.shape[-1], k, s)
        if top or bottom or left or right:
            x = F.pad(x, (left, right, top, bottom))
        return super().forward(x)


@dataclass(frozen=True)
class DroNetConfig:
    """Sizes and input of the ResNet-8."""

    in_channels: int = 3
    """Input channels: 3 (RGB, retrained) or 1 (grayscale, the original)."""
    image_size: int = 128
    """Side of the square input, px (128 retrained, 200 the original)."""
    widths: tuple[int, int, int] = (32, 64, 128)
    """Channels of the three residual blocks (the stem has the first)."""
    dropout: float = 0.5
    """Dropout before the dense heads (training only)."""
    steering_tanh: bool = True
    """Squash the steering output with tanh (retrained); the original's is linear."""
    collision_head: bool = False
    """Build the collision-probability head (the original has it; we train no collision label)."""
    input_mode: str = RGB
    """How a camera frame becomes the input: ``"rgb"`` or ``"dronet_gray"``."""

    def __post_init__(self) -> None:
        if self.in_channels not in (1, 3):
            raise ValueError(f"in_channels must be 1 or 3, got {self.in_channels}")
        if self.image_size < 32:
            raise ValueError(f"image_size must be >= 32 px, got {self.image_size}")
        if len(self.widths) != 3 or min(self.widths) < 1:
            raise ValueError(f"widths must be three positive channel counts, got {self.widths}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.input_mode not in (RGB, GRAY):
            raise ValueError(f"input_mode must be {RGB!r} or {GRAY!r}, got {self.input_mode!r}")
        if (self.input_mode == GRAY) != (self.in_channels == 1):
            raise ValueError(
                f"input_mode {self.input_mode!r} needs in_channels "
                f"{1 if self.input_mode == GRAY else 3}, got {self.in_channels}"
            )
        if self.input_mode == GRAY and self.image_size > min(DRONET_RESIZE_HW):
            raise ValueError(
                f"the {GRAY!r} crop must fit the {DRONET_RESIZE_HW} resize, got {self.image_size}"
            )

    @property
    def feature_side(self) -> int:
        """Side of the last residual block's output map."""
        side = math.ceil(self.image_size / 2)  # stem conv, stride 2, same
        side = (side - 3) // 2 + 1  # max-pool 3×3/2, valid
        for _ in range(3):
            side = math.ceil(side / 2)  # each block's stride-2 conv
        return side

    @property
    def feature_dim(self) -> int:
        """Length of the flattened features before the heads (6272 for the original)."""
        return self.widths[2] * self.feature_side**2


@dataclass(frozen=True)
class PretrainedDroNetConfig(DroNetConfig):
    """The original DroNet: 200×200 grayscale, linear steering, collision head."""

    in_channels: int = 1
    """Grayscale."""
    image_size: int = 200
    """DroNet's 200×200 crop."""
    steering_tanh: bool = False
    """The original steering head is linear."""
    collision_head: bool = True
    """The original has the collision head (its weights are loaded, unused for steering)."""
    input_mode: str = GRAY
    """DroNet's own preprocessing (`dronet_gray_input`)."""


PRETRAINED_CONFIG = PretrainedDroNetConfig()
"""The architecture the original Keras weights fit."""


class DroNetOutput(NamedTuple):
    """What the ResNet-8 predicts for a batch."""

    steering: torch.Tensor
    """(B,) steering / yaw-rate command."""
    collision: torch.Tensor | None
    """(B,) collision probability in [0, 1], or None without the head."""


class ResBlock(nn.Module):
    """DroNet's pre-activation residual block; halves the spatial size."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__()
        self.bn1 = nn.BatchNorm2d(in_ch, eps=BN_EPS)
        self.conv1 = SameConv2d(in_ch, out_ch, 3, stride=2)
        self.bn2 = nn.BatchNorm2d(out_ch, eps=BN_EPS)
        self.conv2 = SameConv2d(out_ch, out_ch, 3, stride=1)
        self.skip = SameConv2d(in_ch, out_ch, 1, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, in, H, W) → (B, out, ceil(H/2), ceil(W/2))."""
        y = self.conv1(F.relu(self.bn1(x)))
        y = self.conv2(F.relu(self.bn2(y)))
        return self.skip(x) + y


class DroNet(nn.Module):
    """ResNet-8: an image batch → steering (and collision probability)."""

    def __init__(self, cfg: DroNetConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or DroNetConfig()
        w1, w2, w3 = self.cfg.widths
        self.stem = SameConv2d(self.cfg.in_channels, w1, 5, stride=2)
        self.pool = nn.MaxPool2d(3, stride=2)
        self.block1 = ResBlock(w1, w1)
        self.block2 = ResBlock(w1, w2)
        self.block3 = ResBlock(w2, w3)
        self.dropout = nn.Dropout(self.cfg.dropout)
        self.steering = nn.Linear(self.cfg.feature_dim, 1)
        self.collision = nn.Linear(self.cfg.feature_dim, 1) if self.cfg.collision_head else None
        self._init_weights()

    def _init_weights(self) -> None:
        # DroNet's initialisers: He-normal in the residual convs, Glorot-uniform elsewhere.
        for name, m in self.named_modules():
            if isinstance(m, nn.Conv2d):
                if name.startswith("block") and not name.endswith("skip"):
                    nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                else:
                    nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    @property
    def device(self) -> torch.device:
        """Where the weights are."""
        return next(self.parameters()).device

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, C, S, S) in [0, 1] → (B, feature_dim), after the ReLU, before dropout."""
        x = self.pool(self.stem(x))  # (B, 32, S/4, S/4)
        x = self.block3(self.block2(self.block1(x)))  # (B, 128, s, s)
        return F.relu(torch.flatten(x, 1))  # channel-major (torch) order

    def forward(self, x: torch.Tensor) -> DroNetOutput:
        """x: (B, C, S, S) in [0, 1] → `DroNetOutput` of (B,) tensors."""
        h = self.dropout(self.features(x))
        steer = self.steering(h).squeeze(-1)  # (B,)
        if self.cfg.steering_tanh:
            steer = torch.tanh(steer)
        coll = torch.sigmoid(self.collision(h)).squeeze(-1) if self.collision is not None else None
        return DroNetOutput(steer, coll)

    def prepare(self, images: torch.Tensor) -> torch.Tensor:
        """Frames → network input, the same in training and in flight.

        Args:
            images: uint8 (B, 3, H, W) RGB frames (the dataset's, or the camera's).

        Returns:
            float (B, C, S, S) in [0, 1] on the weights' device: the resized RGB frame, or
            DroNet's grayscale crop (`dronet_gray_input`).
        """
        if images.ndim != 4 or images.shape[1] != 3:
            raise OrchardNavError(f"expected (B, 3, H, W) RGB frames, got {tuple(images.shape)}")
        x = images.to(self.device)
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
        if self.cfg.input_mode == GRAY:
            return dronet_gray_input(x, self.cfg.image_size)

        return resize_images(x, self.cfg.image_size)


def dronet_gray_input(images: torch.Tensor, crop: int = 200) -> torch.Tensor:
    """DroNet's preprocessing: resize to 320×240, luma, bottom-centre ``crop``×``crop``.

    DroNet's perception node resizes each frame to 320×240 whatever its aspect, converts it
    to grayscale and keeps the bottom ``crop`` rows of the central ``crop`` columns.

    Args:
        images: float (B, 3, H, W) RGB in [0, 1].
        crop: side of the crop, px (200 for the original weights).

    Returns:
        float (B, 1, crop, crop) in [0, 1].
    """
    h, w = DRONET_RESIZE_HW
    if images.shape[-2:] != (h, w):
        images = F.interpolate(images, size=(h, w), mode="bilinear", antialias=True)
    luma = torch.tensor([0.299, 0.587, 0.114], dtype=images.dtype, device=images.device)
    gray = torch.einsum("bchw,c->bhw", images, luma).unsqueeze(1)  # (B, 1, 240, 320)
    left = w // 2 - crop // 2
    return gray[..., h - crop :, left : left + crop].clamp(0.0, 1.0)


@dataclass(frozen=True)
class SteeringMap:
    """How the network's steering output becomes our command: ``clip(sign · gain · s, ±1)``."""

    sign: float = 1.0
    """+1: positive steering turns left, as our command does (REP 103; DroNet feeds its
    steering straight into the ROS ``angular.z`` of the drone, positive = counter-clockwise)."""
    gain: float = 1.0
    """Command per unit steering: DroNet's node clips s to [-1, 1] and sends it as a
    normalised yaw rate, so 1.0 keeps its meaning (full left = our full left, 45 °/s)."""

    def __post_init__(self) -> None:
        if self.sign not in (1.0, -1.0):
            raise ValueError(f"sign must be +1 or -1, got {self.sign}")
        if not 0.0 < self.gain <= 10.0:
            raise ValueError(f"gain must be in (0, 10], got {self.gain}")

    def __call__(self, steering: torch.Tensor) -> torch.Tensor:
        """(B,) steering → (B,) command in [-1, 1]."""
        return (self.sign * self.gain * steering).clamp(-1.0, 1.0)


class DroNetController:
    """The ResNet-8 behind the `Controller` protocol, always in eval mode.

    Eval mode means dropout off and batch norm on its running statistics. The frame is first
    resized to ``frame_size`` exactly as the dataset's training frames are
    (`orchardnav.data.cache.resize_frame`), then prepared by `DroNet.prepare`, so flying sees
    what training saw.
    """

    def __init__(
        self, model: DroNet, steering: SteeringMap | None = None, frame_size: int = 128
    ) -> None:
        self.model = model.eval()
        self.steering = steering or SteeringMap()
        self.frame_size = frame_size

    def reset(self) -> None:
        """No memory between ticks: nothing to forget."""

    @torch.inference_mode()
    def predict(self, obs: Mapping[str, np.ndarray]) -> DroNetOutput:
        """The raw network outputs for this tick's frame, each (1,)."""

        if self.model.training:
            self.model.eval()
        image = np.asarray(obs[OBS_IMAGE])
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise OrchardNavError(
                f"expected a uint8 (H, W, 3) RGB frame, got {image.dtype} {image.shape}"
            )
        frame = resize_frame(image, self.frame_size)  # (3, F, F) uint8, as the dataset's
        return self.model(self.model.prepare(torch.from_numpy(frame)[None]))

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """The command for this tick, in [-1, 1]."""
        return float(self.steering(self.predict(obs).steering)[0])


def load_dronet_controller(run_dir: str | Path, device: str = "cpu") -> DroNetController:
    """The controller of an ``orchardnav train baseline dronet|dronet-pretrained`` run."""
    run = read_run_config(run_dir)
    if run.model not in (NAME, PRETRAINED_NAME):
        raise OrchardNavError(f"{run_dir}: a {run.model!r} run, expected a DroNet run")
    cfg_cls = PretrainedDroNetConfig if run.model == PRETRAINED_NAME else DroNetConfig
    model = DroNet(config_of(cfg_cls, run))
    load_weights(model, Path(run_dir) / WEIGHTS_FILE, run.model)
    steering = from_dict(SteeringMap, run.extra.get("steering", {}))
    frame_size = int(run.extra.get("frame_size", 128))
    return DroNetController(model.to(device), steering, frame_size=frame_size)
