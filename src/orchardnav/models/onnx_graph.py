"""The exported graphs: one module per neural controller, from a camera frame to the command.

Each graph takes what the drone has, with nothing done to it: the camera frame as uint8
(H, W, 3) RGB at its own size, and for the VAE controller the state (6,) float32 (roll, pitch,
vx, vy, yaw rate, height; rad, m/s, rad/s, m). It returns the command, (1,) float32 in [-1, 1].
Resize and normalisation are inside, so the runtime feeds the frame as it comes.

The resize is the dataset's (bilinear, antialiased) computed in float, where ONNX has it:
there is no uint8 antialiased resize in ONNX. The dataset's frames were rounded to whole levels
by torch's uint8 kernel; the graph keeps the fractions (within a level of the training frame,
and continuous, so that ONNX and torch agree to float precision). A frame already at the
network's size is passed through exactly.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from orchardnav.models.dronet import DroNetController
from orchardnav.models.vae import to_model_range
from orchardnav.models.vae_controller import VAEController

FRAME = "frame"
"""Name of the frame input: uint8 (H, W, 3) RGB."""
STATE = "state"
"""Name of the state input: float32 (6,)."""
COMMAND = "command"
"""Name of the output: float32 (1,) in [-1, 1]."""


def square_frame(frame: torch.Tensor, size: int) -> torch.Tensor:
    """uint8 (H, W, 3) → float (1, 3, size, size) in [0, 255]: the dataset's resize
    (`orchardnav.data.cache.resize_frame`) in float arithmetic, unrounded."""
    x = frame.permute(2, 0, 1).unsqueeze(0).float()
    if tuple(x.shape[-2:]) == (size, size):
        return x
    # antialiased bilinear weights are ≥ 0 and sum to 1: the result stays in [0, 255]
    return F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)


class VAEControllerGraph(nn.Module):
    """(frame, state) → command of a `VAEController` (its encoder's μ, then the policy)."""

    inputs = (FRAME, STATE)

    def __init__(self, controller: VAEController) -> None:
        super().__init__()
        self.controller = controller.eval()
        self.size = controller.cfg.vae.image_size

    def forward(self, frame: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        image = to_model_range(square_frame(frame, self.size) / 255.0)
        return self.controller(image, state.reshape(1, -1).float()).clamp(-1.0, 1.0)


class DroNetGraph(nn.Module):
    """frame → command of a `DroNetController` (its frame size, `DroNet.prepare`, the steering
    output through its `SteeringMap`)."""

    inputs = (FRAME,)

    def __init__(self, controller: DroNetController) -> None:
        super().__init__()
        self.model = controller.model.eval()
        self.steering = controller.steering
        self.frame_size = controller.frame_size

    def forward(self, frame: torch.Tensor) -> torch.Tensor:
        x = square_frame(frame, self.frame_size) / 255.0
        return self.steering(self.model(self.model.prepare(x)).steering)
