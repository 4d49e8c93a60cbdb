"""Fit the baselines on the same demonstrations as the VAE controller (paper, Sec. 4.2).

``train_baseline(name, data, out)`` → a run folder (``orchardnav.models.checkpoint``) that
``orchardnav.models.registry.load_controller(out)`` flies, whatever the baseline:

* ``ross2013`` (baseline1): every demonstration frame becomes the Ross et al. (2013) feature
  vector (with ``features.flow`` — off by default: it reads the drone's own turn — its optical
  flow taken against the previous tick of the same episode, whoever flew it; zero for an
  episode's first tick); with ``mirror`` each frame also counts mirrored (the previous frame
  mirrored too, command negated), as the flip augmentation does for the networks. Ridge
  regression on the standardised features, α chosen by cross-validation over the training
  episodes (`fit_ridge`); the held-out episodes give the validation error in ``metrics.json``.
* ``dronet`` (baseline2): the ResNet-8 on 128×128 RGB, MSE to the pilot's command, through
  the same `Trainer` as the latent policy: same augmentation (colour jitter + mirroring
  flip), Adam, batch size, episode split and early stopping.
* ``dronet-pretrained``: the original DroNet Keras weights (the user's HDF5 file) converted
  into the ResNet-8; saved as is, or fine-tuned like ``dronet`` with ``finetune``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from orchardnav.config import to_dict
from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT
from orchardnav.models.checkpoint import WEIGHTS_FILE, Provenance, RunConfig, save_weights
from orchardnav.models.dronet import NAME as DRONET
from orchardnav.models.dronet import (
    PRETRAINED_CONFIG,
    PRETRAINED_NAME,
    DroNet,
    DroNetConfig,
    PretrainedDroNetConfig,
    SteeringMap,
)
from orchardnav.models.features import sequence_features
from orchardnav.models.ross2013 import NAME as ROSS2013
from orchardnav.models.ross2013 import Ross2013Config, Ross2013Model, fit_ridge
from orchardnav.train.common import finish_run, open_dataset, split, start_run
from orchardnav.train.trainer import Trainer, TrainerConfig, TrainTask

log = logging.getLogger(__name__)

BASELINES: tuple[str, ...] = (ROSS2013, DRONET, PRETRAINED_NAME)
"""Names ``orchardnav train baseline NAME`` accepts (also their registry names)."""
BASELINE_HELP: dict[str, str] = {
    ROSS2013: "baseline1: Ross et al. 2013 visual features + ridge regression (α by CV).",
    DRONET: "baseline2: DroNet ResNet-8 on 128×128 RGB, trained like the latent policy.",
    PRETRAINED_NAME: "baseline2 (pre-trained): DroNet's Keras weights (--weights), "
    "converted, optionally fine-tuned (--finetune).",
}
"""One line per baseline, for listings and the CLI."""
LABELS = ("command", "pilot_command")
METRICS_FILE = "metrics.json"


def _check_selection(controlled_by: str, label: str) -> None:
    if controlled_by not in (PILOT, AGENT, "all"):
        raise ValueError(f"controlled_by must be 'pilot', 'agent' or 'all', got {controlled_by!r}")
    if label not in LABELS:
        raise ValueError(f"label must be one of {LABELS}, got {label!r}")


@dataclass(frozen=True)
class Ross2013TrainConfig:
    """How to fit baseline1."""

    model: Ross2013Config = field(default_factory=Ross2013Config)
    """Feature settings (they fix the feature vector the regression reads)."""
    alphas: tuple[float, ...] = tuple(float(a) for a in np.logspace(-2, 5, 15))
    """Candidate ridge strengths; cross-validation picks one."""
    cv_folds: int = 5
    """Cross-validation folds over the training episodes."""
    mirror: bool = True
    """Also fit on the mirrored frames with negated commands (the networks' flip)."""
    val_fraction: float = 0.1
    """Share of episodes held out for the validation error (same split as the networks)."""
    seed: int = 0
    """Seeds the episode split."""
    controlled_by: str = PILOT
    """Ticks to learn from: ``pilot`` (the paper), ``agent`` or ``all``."""
    label: str = "pilot_command"
    """Target column: ``pilot_command`` (the pilot's own, also where a demonstration was
    perturbed) or ``command`` (what flew)."""
    progress: bool = True
    """Show progress bars."""

    def __post_init__(self) -> None:
        if not self.alphas or min(self.alphas) <= 0:
            raise ValueError(f"alphas must be one or more positive numbers, got {self.alphas}")
        if self.cv_folds < 2:
            raise ValueError(f"cv_folds must be >= 2, got {self.cv_folds}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        _check_selection(self.controlled_by, self.label)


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
        _check_selection(self.controlled_by, self.label)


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
        steer = self.model(batch.image).steering.float()  # (B,)
        pred = self.cfg.steering.sign * self.cfg.steering.gain * steer  # unclipped: gradients
        mse = F.mse_loss(pred, batch.command)
        return {"loss": mse, "mse": mse}

    def save_best(self, out_dir: Path) -> None:
        save_weights(self.model, out_dir / WEIGHTS_FILE, self.model_name)


# --- ross2013 -----------------------------------------------------------------------------


def _demonstrations(ds, ids, controlled_by, label, size, max_iteration, cache_dir, progress):
    from orchardnav.data.torch import Demonstrations

    return Demonstrations(
        ds,
        ids,
        size=size,
        controlled_by=None if controlled_by == "all" else controlled_by,
        max_iteration=max_iteration,
        label=label,
        cache_dir=cache_dir,
        progress=progress,
    )


def demonstration_features(
    demos: Any, cfg: Ross2013Config, mirror: bool = False, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Ross et al. features of every demonstration (any flow against the episode's previous tick).

    Args:
        demos: a `Demonstrations` set (its frame cache holds every tick of each episode, so
            the previous tick is there even when someone else flew it).
        cfg: feature settings; ``cfg.features.image_size`` must be the set's frame size.
        mirror: describe the mirrored frames (and mirrored previous frames) instead.
        progress: show a progress bar.

    Returns:
        (features float32 (N, D), episode id (N,)).
    """
    from orchardnav.progress import progress_bar

    if demos.size != cfg.features.image_size:
        raise ValueError(
            f"demonstrations are {demos.size} px, the features read {cfg.features.image_size}"
        )
    out = np.empty((len(demos), cfg.features.dim), dtype=np.float32)
    groups = np.empty(len(demos), dtype=np.int64)
    for i in progress_bar(range(len(demos)), desc="features", disable=not progress, leave=False):
        eid, tick = demos.index(i)
        frames = demos.cache.frames(eid)  # (T, 3, S, S) uint8, every tick of the episode
        pair = np.asarray(frames[max(tick - 1, 0) : tick + 1]).transpose(0, 2, 3, 1)
        episodes = np.array([0, 0]) if tick > 0 else np.array([0])
        out[i] = sequence_features(pair, episodes, cfg.features, mirror=mirror)[-1]
        groups[i] = eid
    return out, groups


def train_ross2013(
    data: Any,
    out_dir: str | Path,
    cfg: Ross2013TrainConfig | None = None,
    max_iteration: int | None = None,
    episodes: list[int] | None = None,
    cache_dir: str | Path | None = None,
) -> Path:
    """Fit baseline1 on the demonstrations in ``data``; returns ``out_dir``.

    ``out_dir`` gets ``model.safetensors`` (the standardisation and regression),
    ``config.yaml``, ``provenance.yaml`` and ``metrics.json`` (chosen α, the cross-validation
    errors, training and validation MSE, feature time per frame).
    """
    cfg = cfg or Ross2013TrainConfig()
    out_dir = Path(out_dir)
    ds = open_dataset(data)
    train_ids, val_ids = split(ds, cfg.val_fraction, cfg.seed, episodes)
    run_cfg = RunConfig(
        ROSS2013, to_dict(cfg.model), to_dict(cfg), extra={"max_iteration": max_iteration}
    )
    prov = Provenance(
        dataset=str(Path(ds.root).resolve()),
        train_episodes=tuple(train_ids),
        val_episodes=tuple(val_ids),
        max_iteration=max_iteration,
    )
    prov = start_run(out_dir, run_cfg, cfg, prov, resume=False)
    size = cfg.model.features.image_size
    sel = (cfg.controlled_by, cfg.label, size, max_iteration, cache_dir, cfg.progress)
    train_demos = _demonstrations(ds, train_ids, *sel)
    if len(train_demos) < 2:
        raise OrchardNavError(
            f"{ds.root}: {len(train_demos)} {cfg.controlled_by} demonstrations in the training "
            f"episodes {train_ids} (max_iteration={max_iteration}); ridge needs at least 2"
        )
    val_demos = _demonstrations(ds, val_ids, *sel) if val_ids else None

    t0 = time.perf_counter()
    x, groups = demonstration_features(train_demos, cfg.model, progress=cfg.progress)
    ms_per_frame = 1e3 * (time.perf_counter() - t0) / len(train_demos)
    y = train_demos.commands.numpy().astype(np.float64)
    if cfg.mirror:
        xm, _ = demonstration_features(train_demos, cfg.model, mirror=True, progress=cfg.progress)
        x, y, groups = np.concatenate([x, xm]), np.concatenate([y, -y]), np.tile(groups, 2)
    log.info("ross2013: %d × %d features (%.1f ms/frame)", *x.shape, ms_per_frame)
    fit = fit_ridge(x, y, groups, cfg.alphas, cfg.cv_folds)
    model = Ross2013Model(cfg.model)
    model.set_fit(fit)

    metrics: dict[str, Any] = {
        "alpha": fit.alpha,
        "cv_mse": {f"{a:.6g}": v for a, v in fit.cv_mse.items()},
        "train_mse": float(np.mean((np.clip(model.predict(x), -1, 1) - y) ** 2)),
        "n_features": int(x.shape[1]),
        "ms_per_frame": ms_per_frame,
    }
    if val_demos is not None and len(val_demos):
        xv, _ = demonstration_features(val_demos, cfg.model, progress=cfg.progress)
        yv = val_demos.commands.numpy().astype(np.float64)
        metrics["val_mse"] = float(np.mean((np.clip(model.predict(xv), -1, 1) - yv) ** 2))
    save_weights(model, out_dir / WEIGHTS_FILE, ROSS2013)
    (out_dir / METRICS_FILE).write_text(json.dumps(metrics, indent=1) + "\n")
    n_val = len(val_demos) if val_demos is not None else 0
    finish_run(out_dir, dataclasses.replace(prov, n_train=len(train_demos), n_val=n_val))
    log.info("ross2013: alpha %.3g, val MSE %s", fit.alpha, metrics.get("val_mse", "-"))
    return out_dir


# --- dronet -------------------------------------------------------------------------------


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
    """
    from orchardnav.models.keras_dronet import WEIGHTS_ENV, load_keras_dronet

    cfg = cfg or DroNetTrainConfig()
    out_dir = Path(out_dir)
    pretrained = isinstance(cfg, PretrainedDroNetTrainConfig)
    if pretrained and not cfg.weights:
        env = os.environ.get(WEIGHTS_ENV, "")
        if not env:
            raise OrchardNavError(
                f"dronet-pretrained: give the path of DroNet's Keras model_weights.h5 "
                f"(--weights PATH or ${WEIGHTS_ENV})"
            )
        cfg = dataclasses.replace(cfg, weights=env)
    name = PRETRAINED_NAME if pretrained else DRONET
    extra = {
        "steering": to_dict(cfg.steering),
        "frame_size": cfg.frame_size,
        "max_iteration": max_iteration,
    }
    run_cfg = RunConfig(name, to_dict(cfg.model), to_dict(cfg), extra=extra)
    tcfg = cfg.trainer
    parent = str(Path(cfg.weights).resolve()) if pretrained else ""

    if pretrained and not cfg.finetune:
        model = load_keras_dronet(cfg.weights, cfg.model)
        prov = start_run(out_dir, run_cfg, cfg, Provenance(parent=parent), resume=False)
        save_weights(model, out_dir / WEIGHTS_FILE, name)
        finish_run(out_dir, prov)
        log.info("%s: converted %s into %s", name, cfg.weights, out_dir)
        return out_dir

    if data is None:
        raise OrchardNavError(f"{name}: training needs a dataset (--data)")
    ds = open_dataset(data)
    if resume:
        prov = start_run(out_dir, run_cfg, cfg, Provenance(), resume=True)
        train_ids, val_ids = list(prov.train_episodes), list(prov.val_episodes)
        max_iteration = prov.max_iteration
    else:
        train_ids, val_ids = split(ds, tcfg.val_fraction, tcfg.seed, episodes)
        prov = Provenance(
            dataset=str(Path(ds.root).resolve()),
            train_episodes=tuple(train_ids),
            val_episodes=tuple(val_ids),
            parent=parent,
            max_iteration=max_iteration,
        )
        prov = start_run(out_dir, run_cfg, cfg, prov, resume=False)
    sel = (cfg.controlled_by, cfg.label, cfg.frame_size, max_iteration, cache_dir, tcfg.progress)
    train_demos = _demonstrations(ds, train_ids, *sel)
    if len(train_demos) == 0:
        raise OrchardNavError(
            f"{ds.root}: no {cfg.controlled_by} demonstrations in the training episodes "
            f"{train_ids} (max_iteration={max_iteration})"
        )
    val_demos = _demonstrations(ds, val_ids, *sel) if val_ids else None
    prov = dataclasses.replace(prov, n_train=len(train_demos), n_val=len(val_demos or ()))
    finish_run(out_dir, prov)
    log.info("%s: %d training demonstrations, %d validation", name, prov.n_train, prov.n_val)

    torch.manual_seed(tcfg.seed)
    model = load_keras_dronet(cfg.weights, cfg.model) if pretrained else DroNet(cfg.model)
    task = DroNetTask(model, cfg, name)
    Trainer(task, tcfg, train_demos, val_demos, out_dir).fit(resume=resume)
    return out_dir


def config_type(name: str) -> type:
    """The training-config class of baseline ``name``."""
    types_ = {
        ROSS2013: Ross2013TrainConfig,
        DRONET: DroNetTrainConfig,
        PRETRAINED_NAME: PretrainedDroNetTrainConfig,
    }
    if name not in types_:
        raise OrchardNavError(f"unknown baseline {name!r}; expected one of {list(BASELINES)}")
    return types_[name]


def default_config(name: str, **kw: Any) -> Any:
    """The training config of baseline ``name``, keywords overriding its fields."""
    cls = config_type(name)
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise OrchardNavError(f"{name}: {exc}") from exc


def train_baseline(
    name: str,
    data: Any,
    out_dir: str | Path,
    cfg: Any = None,
    max_iteration: int | None = None,
    episodes: list[int] | None = None,
    resume: bool = False,
    cache_dir: str | Path | None = None,
) -> Path:
    """Fit baseline ``name`` (one of ``BASELINES``) on ``data`` into ``out_dir``; returns it."""
    cls = config_type(name)
    cfg = cfg if cfg is not None else default_config(name)
    if type(cfg) is not cls:
        raise OrchardNavError(f"baseline {name!r} takes a {cls.__name__}, got {type(cfg).__name__}")
    if name == ROSS2013:
        if resume:
            raise OrchardNavError("ross2013 fits in closed form: there is nothing to resume")
        if data is None:
            raise OrchardNavError("ross2013: training needs a dataset (--data)")
        return train_ross2013(data, out_dir, cfg, max_iteration, episodes, cache_dir)
    return train_dronet(data, out_dir, cfg, max_iteration, episodes, resume, cache_dir)


__all__ = [
    "BASELINES",
    "PRETRAINED_CONFIG",
    "DroNetTask",
    "DroNetTrainConfig",
    "PretrainedDroNetTrainConfig",
    "Ross2013TrainConfig",
    "config_type",
    "default_config",
    "demonstration_features",
    "train_baseline",
    "train_dronet",
    "train_ross2013",
]
