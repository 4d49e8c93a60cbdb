"""The VAE controller: frozen VAE encoder (μ) + latent policy, behind the `Controller` protocol.

One module holds both parts, so a policy run's ``model.safetensors`` is the whole controller
(encoder, policy and the state normalisation) and loads without the VAE run it came from.
At inference the latent is μ, not a sample (the authors' field code). A policy with a memory
(``PolicyConfig.history`` > 1) reads μ of earlier ticks too; the controller keeps them between
`select_action` calls of one flight (`reset` forgets them).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from orchardnav.keys import OBS_IMAGE, OBS_STATE
from orchardnav.models.checkpoint import WEIGHTS_FILE, config_of, load_weights, read_run_config
from orchardnav.models.policy import LatentPolicy, PolicyConfig
from orchardnav.models.vae import VAE, Encoder, VAEConfig, frame_to_model

NAME = "vae_controller"
"""Model name of a policy run (``orchardnav.models.registry``)."""


@dataclass(frozen=True)
class VAEControllerConfig:
    """The two parts' sizes."""

    vae: VAEConfig = field(default_factory=VAEConfig)
    """The VAE whose encoder reads the frame."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """The latent policy."""

    def __post_init__(self) -> None:
        if self.vae.latent_dim != self.policy.latent_dim:
            raise ValueError(
                f"policy.latent_dim ({self.policy.latent_dim}) must equal "
                f"vae.latent_dim ({self.vae.latent_dim})"
            )


class VAEController(nn.Module):
    """Camera frame + state → yaw-rate command in [-1, 1]; a `Controller`."""

    def __init__(self, cfg: VAEControllerConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or VAEControllerConfig()
        self.encoder = Encoder(self.cfg.vae)
        self.policy = LatentPolicy(self.cfg.policy)
        span = self.cfg.policy.history_offsets[-1] + 1
        self._latents: deque[torch.Tensor] = deque(maxlen=span)  # (1, L) μ of the last ticks
        self.eval()

    @classmethod
    def from_parts(cls, vae: VAE, policy: LatentPolicy) -> VAEController:
        """A controller holding copies of ``vae``'s encoder and ``policy``'s weights."""
        ctrl = cls(VAEControllerConfig(vae.cfg, policy.cfg))
        ctrl.encoder.load_state_dict(vae.encoder.state_dict())
        ctrl.policy.load_state_dict(policy.state_dict())
        return ctrl.to(next(policy.parameters()).device).eval()

    @property
    def device(self) -> torch.device:
        """Where the weights are."""
        return next(self.parameters()).device

    @property
    def has_memory(self) -> bool:
        """Whether the policy reads earlier ticks' latents (``PolicyConfig.history`` > 1)."""
        return self.cfg.policy.history > 1

    def forward(self, image: torch.Tensor, state: torch.Tensor,
                past: torch.Tensor | None = None) -> torch.Tensor:
        """image: (B, 3, S, S) in [-1, 1] at the VAE's size, state: (B, 6) raw → (B,) command.

        ``past``: (B, (history - 1)·L) μ of the earlier ticks, newest first (a policy with a
        memory); None: this frame's μ stands for them (a flight's first tick)."""
        mu, _ = self.encoder(image)  # (B, L); μ, no sampling at inference
        if self.has_memory:
            past = mu.repeat(1, self.cfg.policy.history - 1) if past is None else past.to(mu.dtype)
            mu = torch.cat([mu, past], dim=-1)
        return self.policy(mu, state)

    def preprocess(self, image: np.ndarray) -> torch.Tensor:
        """uint8 (H, W, 3) frame, any size → (1, 3, S, S) in [-1, 1] on the weights' device
        (`frame_to_model`)."""
        return frame_to_model(image, self.cfg.vae.image_size, self.device)

    def reset(self) -> None:
        """Forget the earlier ticks' latents (a new flight); the paper's policy has none."""
        self._latents.clear()

    @torch.inference_mode()
    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """The command for this tick, in [-1, 1] (one call per tick of a flight)."""
        if self.training:
            self.eval()
        image = self.preprocess(np.asarray(obs[OBS_IMAGE]))
        # a copy: a recorded state may be a read-only view
        state = torch.as_tensor(np.array(obs[OBS_STATE], dtype=np.float32), device=self.device).reshape(1, -1)
        if not self.has_memory:
            return float(self(image, state)[0].clamp(-1.0, 1.0))
        mu, _ = self.encoder(image)  # (1, L)
        self._latents.append(mu)
        held = len(self._latents)  # the oldest held stands for ticks before the flight's first
        z = torch.cat([self._latents[max(held - 1 - k, 0)] for k in self.cfg.policy.history_offsets], dim=-1)
        return float(self.policy(z, state)[0].clamp(-1.0, 1.0))


def load_vae_controller(run_dir: str | Path, device: str = "cpu") -> VAEController:
    """The controller of a ``orchardnav train policy`` run, in eval mode on ``device``."""
    run = read_run_config(run_dir, model=NAME)
    ctrl = VAEController(config_of(VAEControllerConfig, run))
    load_weights(ctrl, Path(run_dir) / WEIGHTS_FILE, NAME)
    return ctrl.to(device).eval()
