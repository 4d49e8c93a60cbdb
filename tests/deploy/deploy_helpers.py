"""Small controller runs the deploy tests fly and export."""

from __future__ import annotations

import torch

from orchardnav.config import to_dict
from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.vae import VAEConfig
from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

SMALL = VAEControllerConfig(
    VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
    PolicyConfig(latent_dim=8, hidden=(16, 16)),
)
"""An untrained VAE controller small enough to export and fly in a second."""


def small_vae_run(path, gain: float = 3.0):
    """A VAE-controller run folder at ``path`` with `SMALL`'s weights, the policy's scaled by
    ``gain`` (so that its command is not ≈ 0 everywhere and differences show)."""
    path.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    ctrl = VAEController(SMALL)
    with torch.no_grad():
        for p in ctrl.policy.parameters():
            p.mul_(gain)
    save_weights(ctrl, path / "model.safetensors", "vae_controller")
    write_run_config(path, RunConfig("vae_controller", to_dict(SMALL)))
    return path
