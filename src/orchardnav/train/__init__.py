"""orchardnav.train: fitting the VAE, the latent policy and (beside them) the baselines.

The library functions the imitation loop calls::

    from orchardnav.train import (default_config, load_controller, train_baseline,
                                  train_policy, train_vae)
    vae_run = train_vae("runs/ds", "runs/vae", VAETrainConfig())
    pol_run = train_policy(vae_run, "runs/ds", "runs/policy", PolicyTrainConfig(), max_iteration=2)
    controller = load_controller(pol_run)
    ross_run = train_baseline("ross2013", "runs/ds", "runs/ross", default_config("ross2013"))

One module per model: `orchardnav.train.vae`, `.policy`, `.ross2013`, `.dronet`; the shared
run set-up and demonstration loading in `.common`; baseline names → their training in
`.registry`.
"""

from __future__ import annotations

from orchardnav.models.registry import load_controller
from orchardnav.train.dronet import DroNetTrainConfig, PretrainedDroNetTrainConfig, train_dronet
from orchardnav.train.policy import PolicyTrainConfig, train_policy
from orchardnav.train.registry import config_type, default_config, train_baseline
from orchardnav.train.ross2013 import Ross2013TrainConfig, train_ross2013
from orchardnav.train.trainer import FitResult, Trainer, TrainerConfig, TrainTask, resolve_device
from orchardnav.train.vae import VAETrainConfig, train_vae

__all__ = [
    "DroNetTrainConfig",
    "FitResult",
    "PolicyTrainConfig",
    "PretrainedDroNetTrainConfig",
    "Ross2013TrainConfig",
    "TrainTask",
    "Trainer",
    "TrainerConfig",
    "VAETrainConfig",
    "config_type",
    "default_config",
    "load_controller",
    "resolve_device",
    "train_baseline",
    "train_dronet",
    "train_policy",
    "train_ross2013",
    "train_vae",
]
