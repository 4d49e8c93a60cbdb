"""Fit baseline2, DroNet's ResNet-8, or convert the original weights (paper, Sec. 4.2).

``train_dronet(data, out, cfg)`` → a run folder (``orchardnav.models.checkpoint``) that
``orchardnav.models.registry.load_controller(out)`` flies:

* ``dronet`` (`DroNetTrainConfig`): the ResNet-8 on 128×128 RGB, MSE to the pilot's command,
  through the same `Trainer` as the latent policy: same augmentation (colour jitter +
  mirroring flip), Adam, batch size, episode split and early stopping.
* ``dronet-pretrained`` (`PretrainedDroNetTrainConfig`): the original DroNet Keras weights
  (the user's HDF5 file) converted into the ResNet-8; saved as is, or fine-tuned like
  ``dronet`` with ``finetune``.

Under torchrun (``torchrun --nproc-per-node N -m orchardnav train baseline dronet …``) a fit
trains data-parallel on N ranks (`orchardnav.train.distributed`); converting alone does not.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F

from orchardnav.config import to_dict
from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.errors import OrchardNavError
from orchardnav.keys import PILOT
from orchardnav.models.checkpoint import WEIGHTS_FILE, Provenance, RunConfig, save_weights
from orchardnav.models.dronet import (
    NAME,
    PRETRAINED_NAME,
    DroNet,
    DroNetConfig,
    PretrainedDroNetConfig,
    SteeringMap,
)
from orchardnav.models.keras_dronet import WEIGHTS_ENV, load_keras_dronet
from orchardnav.train.common import (
    check_selection,
    finish_run,
    load_demonstrations,
    open_dataset,
    run_folder_guard,
    split,
    start_run,
)
from orchardnav.train.distributed import refuse_torchrun, session
from orchardnav.train.trainer import Trainer, TrainerConfig, TrainTask

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DroNetTrainConfig:
    """How to fit baseline2; trainer and augmentation default to the latent policy's."""

    model: DroNetConfig = field(default_factory=DroNetConfig)
    """ResNet-8 sizes (128×128 RGB, tanh output)."""
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    """Optimiser, schedule, early stopping, device (the policy's defaults)."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    """Colour jitter and mirroring flip of the training frames (the policy's defaults)."""
    frame_size: int = 128
    """Side of the dataset frames read (and of flying frames, resized the same way), px."""
    steering: SteeringMap = field(default_factory=SteeringMap)
    """Network steering → command (identity for the retrained network)."""
    controlled_by: str = PILOT
    """Ticks to learn from: ``pilot`` (the paper), ``agent`` or ``all``."""
    label: str = "pilot_command"
    """Target column: ``pilot_command`` (the pilot's own, also where a demonstration was
    perturbed) or ``command`` (what flew)."""

    def __post_init__(self) -> None:
        if self.frame_size < 16:
            raise ValueError(f"frame_size must be >= 16 px, got {self.frame_size}")
        check_selection(self.controlled_by, self.label)


@dataclass(frozen=True)
class PretrainedDroNetTrainConfig(DroNetTrainConfig):
    """The original DroNet: converted from Keras, optionally fine-tuned like ``dronet``."""

    model: PretrainedDroNetConfig = field(default_factory=PretrainedDroNetConfig)
    """The original architecture (200×200 grayscale, both heads)."""
    weights: str = ""
    """Path of DroNet's Keras ``model_weights.h5`` (not shipped with orchardnav); empty:
    ``$ORCHARDNAV_DRONET_WEIGHTS``."""
    finetune: bool = False
    """Fine-tune on the demonstrations (else: convert and save only)."""


class ImageBatch(NamedTuple):
    """A prepared DroNet batch."""

    image: torch.Tensor
    """(B, C, S, S) network input in [0, 1]."""
    command: torch.Tensor
    """(B,) target command, negated where the frame is mirrored."""


class DroNetTask(TrainTask):
    """DroNet's hooks: uint8 frames → augmented → `DroNet.prepare` → MSE to the command."""

    convolutional = True
    data_parallel = True

    def __init__(self, model: DroNet, cfg: DroNetTrainConfig, name: str) -> None:
        self.model = model
        self.cfg = cfg
        self.model_name = name

    def prepare_batch(self, batch: Any, train: bool, rng: torch.Generator) -> ImageBatch:
        device = self.model.device
        image = batch.image.to(device, non_blocking=True)  # (B, 3, F, F) uint8
        state = batch.state.to(device, non_blocking=True)
        command = batch.command.to(device, non_blocking=True).float()
        if train:
            x, _, command = augment_batch(image, state, command, self.cfg.augment, rng)
        else:
            x = image.float() / 255.0
        return ImageBatch(self.model.prepare(x), command)

    def losses(self, batch: ImageBatch, train: bool, rng: torch.Generator) -> dict:
        steer = self.net(batch.image).steering.float()  # (B,)
        pred = self.cfg.steering.sign * self.cfg.steering.gain * steer  # unclipped: gradients
        mse = F.mse_loss(pred, batch.command)
        return {"loss": mse, "mse": mse}

    def save_best(self, out_dir: Path) -> None:
        save_weights(self.model, out_dir / WEIGHTS_FILE, self.model_name)


@run_folder_guard
def train_dronet(
    data: Any,
    out_dir: str | Path,
    cfg: DroNetTrainConfig | None = None,
    max_iteration: int | None = None,
    episodes: list[int] | None = None,
    resume: bool = False,
    cache_dir: str | Path | None = None,
) -> Path:
    """Fit baseline2, or convert (and optionally fine-tune) the pre-trained DroNet.

    Args:
        data: a flight dataset path or `FlightDataset`; may be None for a pre-trained run
            without fine-tuning.
        out_dir: the run folder to write (or to resume).
        cfg: a `DroNetTrainConfig` (``dronet``) or `PretrainedDroNetTrainConfig`
            (``dronet-pretrained``).
        max_iteration: use demonstrations of imitation iterations ≤ this (default all).
        episodes: episode ids to use (default all); split by episode into train/val.
        resume: continue a killed run in ``out_dir``.
        cache_dir: where the resized-frame cache lives (default inside the dataset).

    Returns:
        ``out_dir``; ``load_controller(out_dir)`` flies the weights with the lowest
        validation loss (the converted weights when not fine-tuned).

    Under torchrun every rank calls it, as `orchardnav.train.vae.train_vae`'s ranks do.
    """

    cfg = cfg or DroNetTrainConfig()
    out_dir = Path(out_dir)
    pretrained = isinstance(cfg, PretrainedDroNetTrainConfig)
    if pretrained and not cfg.weights:
        env = os.environ.get(WEIGHTS_ENV, "")
        if not env:
            raise OrchardNavError(
                f"{PRETRAINED_NAME}: give the path of DroNet's Keras model_weights.h5 "
                f"(--weights PATH or ${WEIGHTS_ENV})"
            )
        cfg = dataclasses.replace(cfg, weights=env)
    name = PRETRAINED_NAME if pretrained else NAME
    extra = {
        "steering": to_dict(cfg.steering),
        "frame_size": cfg.frame_size,
        "max_iteration": max_iteration,
    }
    run_cfg = RunConfig(name, to_dict(cfg.model), to_dict(cfg), extra=extra)
    tcfg = cfg.trainer
    parent = str(Path(cfg.weights).resolve()) if pretrained else ""

    if pretrained and not cfg.finetune:
        refuse_torchrun(f"{name} without --finetune (converting the Keras weights)")
        model = load_keras_dronet(cfg.weights, cfg.model)
        prov = start_run(out_dir, run_cfg, cfg, Provenance(parent=parent), resume=False)
        save_weights(model, out_dir / WEIGHTS_FILE, name)
        finish_run(out_dir, prov)
        log.info("%s: converted %s into %s", name, cfg.weights, out_dir)
        return out_dir

    if data is None:
        raise OrchardNavError(f"{name}: training needs a dataset (--data)")
    ds = open_dataset(data)
    with session(tcfg.device, tcfg.dist_backend) as dist:
        if resume:
            prov = dist.main_only(lambda: start_run(out_dir, run_cfg, cfg, Provenance(), resume=True))
            train_ids, val_ids = list(prov.train_episodes), list(prov.val_episodes)
            max_iteration = prov.max_iteration
        else:
            train_ids, val_ids = split(ds, tcfg.val_fraction, tcfg.seed, episodes, cfg.controlled_by,
                                       cfg.label, max_iteration)
            fresh = Provenance(
                dataset=str(Path(ds.root).resolve()),
                train_episodes=tuple(train_ids),
                val_episodes=tuple(val_ids),
                parent=parent,
                max_iteration=max_iteration,
            )
            prov = dist.main_only(lambda: start_run(out_dir, run_cfg, cfg, fresh, resume=False))
        sel = (cfg.controlled_by, cfg.label, cfg.frame_size, max_iteration, cache_dir,
               tcfg.progress and dist.is_main)
        train_demos = dist.main_first(lambda: load_demonstrations(ds, train_ids, *sel))  # rank 0 caches
        if len(train_demos) == 0:
            raise OrchardNavError(
                f"{ds.root}: no {cfg.controlled_by} demonstrations in the training episodes "
                f"{train_ids} (max_iteration={max_iteration})"
            )
        val_demos = dist.main_first(lambda: load_demonstrations(ds, val_ids, *sel)) if val_ids else None
        prov = dataclasses.replace(prov, n_train=len(train_demos), n_val=len(val_demos or ()))
        dist.main_only(lambda: finish_run(out_dir, prov))
        if dist.is_main:
            log.info("%s: %d training demonstrations, %d validation", name, prov.n_train, prov.n_val)

        torch.manual_seed(tcfg.seed)
        model = load_keras_dronet(cfg.weights, cfg.model) if pretrained else DroNet(cfg.model)
        if dist.distributed and model.collision is not None:
            # No collision label: the head gets no gradient, and DDP refuses a step without one.
            model.collision.requires_grad_(False)
        task = DroNetTask(model, cfg, name)
        Trainer(task, tcfg, train_demos, val_demos, out_dir, dist=dist).fit(resume=resume)
    return out_dir
