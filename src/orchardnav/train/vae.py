"""Fit the VAE on every frame of a flight dataset (paper, Sec. 3.2.1 and 4.2).

``train_vae(data, out)`` → a run folder (``orchardnav.models.checkpoint``) with the best VAE,
``recon/epoch_NNN.png`` (originals above, reconstructions from μ below, one per epoch),
``metrics.jsonl`` and TensorBoard logs in ``tb/``. Under torchrun (``torchrun --nproc-per-node N
-m orchardnav train vae …``) it trains data-parallel on N ranks (`orchardnav.train.distributed`)
into the same run folder.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from orchardnav.config import to_dict
from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.data.torch import ImageFrames
from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import WEIGHTS_FILE, Provenance, RunConfig, save_weights
from orchardnav.models.registry import load_model
from orchardnav.models.vae import VAE, VAEConfig, to_model_range, vae_losses
from orchardnav.train.common import finish_run, open_dataset, run_folder_guard, split, start_run
from orchardnav.train.distributed import Distributed, session
from orchardnav.train.trainer import Trainer, TrainerConfig, TrainTask

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VAETrainConfig:
    """How to fit the VAE; the defaults are the paper's / the authors'."""

    model: VAEConfig = field(default_factory=VAEConfig)
    """VAE sizes (image side, latent size, channels)."""
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    """Optimiser, schedule, early stopping, device."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    """Colour jitter and horizontal flip applied to training frames."""
    beta: float = 3.0
    """Weight of the KL term (paper: 3)."""
    recon_grid: int = 8
    """Validation frames in the per-epoch reconstruction grid; 0 = no grid."""

    def __post_init__(self) -> None:
        if not self.beta >= 0:
            raise ValueError(f"beta must be >= 0, got {self.beta}")
        if self.recon_grid < 0:
            raise ValueError(f"recon_grid must be >= 0, got {self.recon_grid}")


class VAETask(TrainTask):
    """The VAE's hooks: uint8 frames → augmented [-1, 1] → recon + β·KL."""

    model_name = "vae"
    convolutional = True
    data_parallel = True

    def __init__(self, model: VAE, cfg: VAETrainConfig, grid: torch.Tensor | None) -> None:
        self.model = model
        self.cfg = cfg
        self.grid = grid  # (G, 3, S, S) uint8 fixed frames for the reconstruction grid

    def prepare_batch(self, batch: Any, train: bool, rng: torch.Generator) -> torch.Tensor:
        device = next(self.model.parameters()).device
        images = batch.to(device, non_blocking=True)  # (B, 3, S, S) uint8
        if train:
            x, _, _ = augment_batch(images, None, None, self.cfg.augment, rng)
        else:
            x = images.float() / 255.0
        return to_model_range(x)  # (B, 3, S, S) in [-1, 1]

    def losses(self, batch: torch.Tensor, train: bool, rng: torch.Generator) -> dict:
        return vae_losses(self.net(batch, rng), batch, self.cfg.beta)

    def save_best(self, out_dir: Path) -> None:
        save_weights(self.model, out_dir / WEIGHTS_FILE, self.model_name)

    @torch.no_grad()
    def on_epoch_end(self, trainer: Trainer, epoch: int, metrics: dict[str, float]) -> None:
        if self.grid is None:
            return
        x = to_model_range(self.grid.to(trainer.device))
        with trainer.autocast():
            mu, _ = self.model.encode(x)
            recon = self.model.decode(mu)
        grid = reconstruction_grid(x.float(), recon.float())  # (3, 2S, G·S) in [0, 1]
        path = trainer.out_dir / "recon" / f"epoch_{epoch + 1:03d}.png"
        save_png(grid, path)
        trainer.writer.add_image("val/reconstruction", grid, trainer.global_step)


def reconstruction_grid(originals: torch.Tensor, recons: torch.Tensor) -> torch.Tensor:
    """(G, 3, S, S) originals and reconstructions in [-1, 1] → (3, 2S, G·S) image in [0, 1]."""
    top = torch.cat(list(originals), dim=-1)  # (3, S, G·S)
    bottom = torch.cat(list(recons), dim=-1)
    return ((torch.cat([top, bottom], dim=-2) + 1.0) / 2.0).clamp(0.0, 1.0).cpu()


def save_png(image: torch.Tensor, path: Path) -> None:
    """(3, H, W) float in [0, 1] → PNG."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    arr = (image.permute(1, 2, 0).numpy() * 255.0 + 0.5).astype(np.uint8)
    Image.fromarray(arr).save(path)


@run_folder_guard
def train_vae(
    data: Any,
    out_dir: str | Path,
    cfg: VAETrainConfig | None = None,
    episodes: list[int] | None = None,
    resume: bool = False,
    cache_dir: str | Path | None = None,
    init_from: str | Path | None = None,
) -> Path:
    """Fit the VAE on every frame of ``data`` (all controllers: the VAE needs no labels).

    Args:
        data: a flight dataset path or `FlightDataset`.
        out_dir: the run folder to write (or to resume).
        cfg: settings (default: the paper's).
        episodes: episode ids to use (default all); split by episode into train/val.
        resume: continue a killed run in ``out_dir`` where it stopped.
        cache_dir: where the resized-frame cache lives (default inside the dataset).
        init_from: a VAE run folder of the same sizes whose weights the fit starts from (a
            fine-tune); default: fresh weights.

    Returns:
        ``out_dir``; its ``model.safetensors`` is the VAE with the lowest validation loss.

    Under torchrun every rank calls it: rank 0 makes the run folder and the frame cache before
    the others read them, each rank trains on its shard (``batch_size`` frames a step each),
    rank 0 writes the results.
    """

    cfg = cfg or VAETrainConfig()
    out_dir = Path(out_dir)
    ds = open_dataset(data)
    tcfg = cfg.trainer
    run_cfg = RunConfig("vae", to_dict(cfg.model), to_dict(cfg))
    with session(tcfg.device, tcfg.dist_backend) as dist:
        if resume:
            prov = dist.main_only(lambda: start_run(out_dir, run_cfg, cfg, Provenance(), resume=True))
            train_ids, val_ids = list(prov.train_episodes), list(prov.val_episodes)
        else:
            train_ids, val_ids = split(ds, tcfg.val_fraction, tcfg.seed, episodes)
            fresh = Provenance(
                dataset=str(Path(ds.root).resolve()),
                train_episodes=tuple(train_ids), val_episodes=tuple(val_ids),
                parent=str(Path(init_from).resolve()) if init_from is not None else "",
            )
            prov = dist.main_only(lambda: start_run(out_dir, run_cfg, cfg, fresh, resume=False))
        size, shown = cfg.model.image_size, tcfg.progress and dist.is_main

        def frames(ids: list[int]) -> ImageFrames:
            return ImageFrames(ds, ids, size=size, cache_dir=cache_dir, progress=shown)

        train_set = dist.main_first(lambda: frames(train_ids))  # rank 0 fills the cache
        val_set = dist.main_first(lambda: frames(val_ids)) if val_ids else None
        prov = dataclasses.replace(prov, n_train=len(train_set), n_val=len(val_set or ()))
        dist.main_only(lambda: finish_run(out_dir, prov))
        if dist.is_main:
            log.info("VAE: %d training frames, %d validation frames", prov.n_train, prov.n_val)
        _fit_vae(out_dir, cfg, train_set, val_set, resume, init_from, dist)
    return out_dir


def _fit_vae(out_dir: Path, cfg: VAETrainConfig, train_set: ImageFrames, val_set: ImageFrames | None,
             resume: bool, init_from: str | Path | None, dist: Distributed) -> None:
    """Build the VAE (fresh, or from ``init_from``) and fit it (`train_vae`'s second half)."""
    tcfg = cfg.trainer
    grid = None
    if cfg.recon_grid:
        source = val_set if val_set is not None else train_set
        idx = np.linspace(0, len(source) - 1, min(cfg.recon_grid, len(source))).astype(int)
        grid = torch.stack([source[int(i)] for i in idx])  # (G, 3, S, S) uint8
    torch.manual_seed(tcfg.seed)
    model = VAE(cfg.model)
    if init_from is not None:
        start: VAE = load_model(init_from, model="vae", device="cpu")
        if start.cfg != cfg.model:
            raise OrchardNavError(f"{init_from}: a VAE of other sizes ({start.cfg}) cannot start a "
                                  f"fit of {cfg.model}")
        model.load_state_dict(start.state_dict())
    task = VAETask(model, cfg, grid)
    Trainer(task, tcfg, train_set, val_set, out_dir, dist=dist).fit(resume=resume)
