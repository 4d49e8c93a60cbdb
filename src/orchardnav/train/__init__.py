"""orchardnav.train: fitting the VAE, the latent policy and (beside them) the baselines.

The library functions the imitation loop calls::

    from orchardnav.train import train_vae, train_policy, load_controller
    vae_run = train_vae("runs/ds", "runs/vae", VAETrainConfig())
    pol_run = train_policy(vae_run, "runs/ds", "runs/policy", PolicyTrainConfig(), max_iteration=2)
    controller = load_controller(pol_run)
"""

from __future__ import annotations

from orchardnav.models.registry import load_controller
from orchardnav.train.policy import PolicyTrainConfig, train_policy
from orchardnav.train.trainer import FitResult, Trainer, TrainerConfig, TrainTask, resolve_device
from orchardnav.train.vae import VAETrainConfig, train_vae

__all__ = [
    "FitResult",
    "PolicyTrainConfig",
    "TrainTask",
    "Trainer",
    "TrainerConfig",
    "VAETrainConfig",
    "load_controller",
    "resolve_device",
    "train_policy",
    "train_vae",
]
