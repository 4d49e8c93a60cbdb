"""A small, generic training loop: hooks, validation, early stopping, checkpoints, resume.

One step reads as named hooks (STYLE.md): ``prepare_batch`` → ``losses`` (a dict with a
``"loss"`` entry) → `Trainer.step` → `Trainer.log`. What is trained is a `TrainTask`; the VAE,
the latent policy and the DroNet baseline are each a small subclass::

    class DroNetTask(TrainTask):
        model_name = "dronet"
        def prepare_batch(self, batch, train, rng):      # Sample → device tensors, augmented
            ...
        def losses(self, batch, train, rng):
            return {"loss": F.mse_loss(self.model(batch.image, batch.state), batch.command)}

    Trainer(task, TrainerConfig(...), train_set, val_set, out_dir).fit()

The run folder gets ``model.safetensors`` (the best weights, via `TrainTask.save_best`),
``resume.pt`` (everything needed to go on after a kill: weights, optimiser, AMP scaler, RNG
states, counters), ``metrics.jsonl`` (one line per epoch) and ``tb/`` (TensorBoard).
Batches are drawn from a permutation seeded by (seed, epoch), and a resume mid-epoch skips the
batches already done, so a killed and resumed run retraces the uninterrupted one.

Data-parallel under torchrun (``Trainer(..., dist=Distributed)``, `orchardnav.train.distributed`):
each rank trains on its strided shard of the epoch's permutation, ``batch_size`` samples a step
(per rank), through a `DistributedDataParallel` wrapper that averages the gradients; epoch
metrics and validation losses are summed over the ranks, so every rank decides early stopping
alike; rank 0 alone writes the run folder, and ``resume.pt`` holds every rank's RNG state.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import math
import os
import time
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset, Sampler

from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import (
    RESUME_FILE,
    load_resume_state,
    save_resume_state,
)
from orchardnav.progress import progress_bar
from orchardnav.train.distributed import BACKENDS, Distributed, rank_seed, shard_indices

log = logging.getLogger(__name__)

DEVICES = ("auto", "cpu", "cuda")
AMP_MODES = ("auto", "off", "bf16", "fp16")


@dataclass(frozen=True)
class TrainerConfig:
    """How to fit: optimiser, schedule, stopping, hardware. Defaults: the authors' values."""

    epochs: int = 200
    """Most passes over the training set (authors: up to 200)."""
    batch_size: int = 128
    """Samples per optimiser step (authors: 128); under torchrun per rank, so one step averages
    the gradients of WORLD_SIZE × this many (the learning rate is not scaled)."""
    lr: float = 5e-5
    """Adam learning rate (authors: 5e-5)."""
    weight_decay: float = 0.0
    """Adam L2 weight decay."""
    grad_clip: float = 0.0
    """Clip the gradient norm to this; 0 = no clipping."""
    val_fraction: float = 0.1
    """Share of episodes held out for validation and early stopping."""
    patience: int = 10
    """Stop after this many epochs without a validation improvement; 0 = never stop early."""
    min_delta: float = 0.0
    """Smallest drop of the validation loss that counts as an improvement."""
    seed: int = 0
    """Seeds the initial weights, the batch order, augmentation and latent sampling."""
    device: str = "auto"
    """auto (CUDA when there is one), cpu or cuda."""
    amp: str | bool = "auto"
    """Mixed precision: ``auto`` (on CUDA bfloat16 where supported, else float16 with loss
    scaling; on a CPU with native bfloat16, AMX or AVX512-BF16, bfloat16 for the models with
    convolutions; else full precision), ``off``, ``bf16`` or ``fp16`` (CUDA only). ``true`` and
    ``false`` (older configs) mean ``auto`` and ``off``."""
    channels_last: bool = True
    """Keep convolution weights and images in channels-last memory order (faster convolutions
    on CPU and CUDA; no effect on models without convolutions)."""
    num_workers: int = -1
    """Data-loading worker processes; -1 = 0 on CPU, up to 8 on CUDA."""
    max_steps_per_epoch: int = 0
    """Cap on optimiser steps per epoch (quick runs, benchmarks); 0 = the whole set."""
    checkpoint_every: int = 0
    """Also save the resume state every this many steps inside an epoch; 0 = per epoch only."""
    log_every: int = 10
    """Write training scalars to TensorBoard every this many steps."""
    progress: bool = True
    """Show tqdm progress bars."""
    dist_backend: str = "auto"
    """Process-group backend under torchrun: auto (nccl on CUDA, gloo on CPU), gloo or nccl;
    unused in a single process."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr must be a positive number, got {self.lr}")
        for name in ("weight_decay", "grad_clip", "min_delta"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        for name in ("patience", "max_steps_per_epoch", "checkpoint_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.num_workers < -1:
            raise ValueError(f"num_workers must be >= -1, got {self.num_workers}")
        if self.device not in DEVICES:
            raise ValueError(f"device must be one of {DEVICES}, got {self.device!r}")
        if isinstance(self.amp, bool):
            object.__setattr__(self, "amp", "auto" if self.amp else "off")
        if self.amp not in AMP_MODES:
            raise ValueError(f"amp must be one of {AMP_MODES}, got {self.amp!r}")
        if self.dist_backend not in BACKENDS:
            raise ValueError(f"dist_backend must be one of {BACKENDS}, got {self.dist_backend!r}")


def resolve_device(device: str) -> torch.device:
    """``auto`` → CUDA when available, else CPU; asking for CUDA without one is an error."""
    if device not in DEVICES:
        raise OrchardNavError(f"device must be one of {DEVICES}, got {device!r}")
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise OrchardNavError("device 'cuda' asked for, but torch sees no CUDA device")
    return torch.device(device)


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AMX-BF16 or AVX512-BF16, from
    ``/proc/cpuinfo``); elsewhere torch emulates it, slower than float32."""
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def amp_dtype(device: torch.device, mode: str, convolutional: bool = True) -> torch.dtype | None:
    """The autocast dtype for ``device`` under ``mode`` (`AMP_MODES`), or None for full precision.

    ``auto`` uses bfloat16 on a CPU only for ``convolutional`` models on a CPU with native
    bfloat16 (there the paper's VAE trains 1.9× faster, ``bench train``; a small MLP gains
    nothing and loses precision).
    """
    if mode not in AMP_MODES:
        raise OrchardNavError(f"amp must be one of {AMP_MODES}, got {mode!r}")
    if mode == "off":
        return None
    if device.type == "cuda":
        if mode == "fp16":
            return torch.float16
        if mode == "bf16" and not torch.cuda.is_bf16_supported():
            raise OrchardNavError("amp 'bf16' asked for, but this CUDA device has no bfloat16")
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    if mode == "fp16":
        raise OrchardNavError("amp 'fp16' needs a CUDA device; on a CPU use 'bf16' or 'off'")
    if mode == "bf16" or (convolutional and cpu_has_native_bf16()):
        return torch.bfloat16
    return None


class TrainTask:
    """What a `Trainer` fits. Subclass and fill in the hooks.

    Attributes:
        model: the module whose state is checkpointed and resumed (it may hold frozen parts).
        model_name: registry name written with the weights.
        convolutional: whether a step is mostly convolutions (``amp: auto`` then uses bfloat16
            on a CPU with native bfloat16, and ``channels_last`` applies).
        data_parallel: whether `losses` calls the model through `net`, so that data-parallel
            training averages its gradients (a `Trainer` with several ranks refuses other tasks).
    """

    model: nn.Module
    model_name: str = ""
    convolutional: bool = False
    data_parallel: bool = False
    _net: nn.Module | None = None

    @property
    def net(self) -> nn.Module:
        """What a training step's forward calls: `model`, or during the training epochs of a
        data-parallel run its `DistributedDataParallel` wrapper (whose backward averages the
        gradients over the ranks). Validation, checkpoints and grids use `model` itself."""
        return self.model if self._net is None else self._net

    def trainable_parameters(self) -> Iterable[nn.Parameter]:
        """Parameters the optimiser updates (default: all that require grad)."""
        return [p for p in self.model.parameters() if p.requires_grad]

    def set_mode(self, train: bool) -> None:
        """Switch train/eval mode (override to keep frozen parts in eval mode)."""
        self.model.train(train)

    def prepare_batch(self, batch: Any, train: bool, rng: torch.Generator) -> Any:
        """Move a collated batch to the device and augment it (training only)."""
        raise NotImplementedError

    def losses(self, batch: Any, train: bool, rng: torch.Generator) -> dict[str, torch.Tensor]:
        """Scalar losses; ``"loss"`` is minimised, the others are logged."""
        raise NotImplementedError

    def batch_size(self, batch: Any) -> int:
        """Samples in a prepared batch (for throughput)."""
        first = batch[0] if isinstance(batch, Sequence) else batch
        return int(first.shape[0])

    def save_best(self, out_dir: Path) -> None:
        """Write the weights that gave the best validation loss (``model.safetensors``)."""
        raise NotImplementedError

    def on_epoch_end(self, trainer: Trainer, epoch: int, metrics: dict[str, float]) -> None:
        """After validation of each epoch (e.g. save a grid of reconstructions); on rank 0 only."""


@dataclass
class FitResult:
    """How a fit ended."""

    best_val_loss: float
    """Lowest validation loss seen (training loss when there was no validation set)."""
    best_epoch: int
    """Epoch (0-based) of that loss."""
    epochs_run: int
    """Epochs completed, including those before a resume."""
    stopped_early: bool
    """True when patience ran out before ``epochs``."""
    history: list[dict[str, float]] = field(default_factory=list)
    """Per-epoch metrics (what ``metrics.jsonl`` holds)."""


class _EpochSampler(Sampler[int]):
    """Rank ``rank``'s shard of a seeded permutation (`shard_indices`), from ``start`` on."""

    def __init__(self, n: int, seed: int, epoch: int, start: int = 0, world_size: int = 1,
                 rank: int = 0) -> None:
        self.n, self.seed, self.epoch, self.start = n, seed, epoch, start
        self.world_size, self.rank = world_size, rank

    def __iter__(self) -> Iterator[int]:
        shard = shard_indices(self.n, self.seed, self.epoch, self.world_size, self.rank)
        return iter(shard[self.start :].tolist())

    def __len__(self) -> int:
        return max(0, self.n // self.world_size - self.start)


def _merge_sums(parts: list[tuple[dict[str, float], int]]) -> dict[str, float]:
    """Per-rank (sums of sample-weighted losses, sample count) → the mean losses over all."""
    sums: dict[str, float] = {}
    count = 0
    for part_sums, part_count in parts:  # rank order: the same result on every rank
        for k, v in part_sums.items():
            sums[k] = sums.get(k, 0.0) + v
        count += part_count
    return {k: v / max(count, 1) for k, v in sums.items()}


class Trainer:
    """Fits a `TrainTask` on a training set, validating and checkpointing every epoch.

    ``dist``: this process's rank of a data-parallel run (`orchardnav.train.distributed.session`);
    None or one rank: a single process. Every rank builds its own Trainer over the whole
    datasets, with the same config and the same initial weights.
    """

    def __init__(
        self,
        task: TrainTask,
        cfg: TrainerConfig,
        train_set: Dataset,
        val_set: Dataset | None,
        out_dir: str | Path,
        collate_fn: Any = None,
        dist: Distributed | None = None,
    ) -> None:
        if len(train_set) == 0:  # type: ignore[arg-type]
            raise OrchardNavError("nothing to train on: the training set is empty")
        self.dist = dist if dist is not None and dist.distributed else None
        self.world_size = self.dist.world_size if self.dist else 1
        self.rank = self.dist.rank if self.dist else 0
        self.is_main = self.rank == 0
        if self.dist and not task.data_parallel:
            raise OrchardNavError(f"the {task.model_name or type(task).__name__!r} task does not "
                                  f"train data-parallel; start it without torchrun")
        if len(train_set) < self.world_size:  # type: ignore[arg-type]
            raise OrchardNavError(f"the training set has {len(train_set)} samples, fewer than the "  # type: ignore[arg-type]
                                  f"{self.world_size} ranks it would be shared among")
        self.task, self.cfg = task, cfg
        self.train_set, self.val_set = train_set, val_set
        if val_set is not None and len(val_set) == 0:  # type: ignore[arg-type]
            self.val_set = None
        self.out_dir = Path(out_dir)
        self.collate_fn = collate_fn
        self.device = self.dist.device if self.dist else resolve_device(cfg.device)
        self.amp_dtype = amp_dtype(self.device, cfg.amp, task.convolutional)
        self.channels_last = cfg.channels_last and task.convolutional
        task.model.to(self.device)
        if self.channels_last:
            task.model.to(memory_format=torch.channels_last)
        params = list(task.trainable_parameters())
        if not params:
            raise ValueError("the task has no trainable parameters")
        self.ddp: DistributedDataParallel | None = None
        """Data-parallel, the model's DDP wrapper while `fit` runs."""
        self.optimizer = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.scaler = torch.amp.GradScaler(
            "cuda", enabled=self.amp_dtype == torch.float16
        )
        self.rng = torch.Generator(device=self.device).manual_seed(rank_seed(cfg.seed, self.rank))
        self.epoch = 0
        self.step_in_epoch = 0
        self.global_step = 0
        self.best = math.inf
        self.best_epoch = -1
        self.bad_epochs = 0
        self.finished = False
        self.stopped_early = False
        self.history: list[dict[str, float]] = []
        self._writer: Any = None

    # --- the step, as hooks ------------------------------------------------------------

    def autocast(self) -> contextlib.AbstractContextManager:
        """Mixed precision when `amp_dtype` chose it; a no-op otherwise."""
        if self.amp_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=self.amp_dtype)

    def step(self, losses: dict[str, torch.Tensor]) -> None:
        """Backward on ``losses["loss"]`` and one optimiser update."""
        loss = losses["loss"]
        if not torch.isfinite(loss):
            raise OrchardNavError(
                f"loss became {float(loss.detach())} at step {self.global_step}; "
                "lower --lr or check the data"
            )
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        if self.cfg.grad_clip > 0:
            self.scaler.unscale_(self.optimizer)
            nn.utils.clip_grad_norm_(
                [p for g in self.optimizer.param_groups for p in g["params"]], self.cfg.grad_clip
            )
        self.scaler.step(self.optimizer)
        self.scaler.update()

    def log(self, scalars: dict[str, float], prefix: str, step: int) -> None:
        """Write scalars to TensorBoard under ``prefix/`` (rank 0 only)."""
        if not self.is_main:
            return
        writer = self.writer
        for key, value in scalars.items():
            writer.add_scalar(f"{prefix}/{key}", value, step)

    @property
    def writer(self) -> Any:
        """The TensorBoard writer (``out_dir/tb``), opened on first use."""
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(self.out_dir / "tb"))
        return self._writer

    # --- loaders -----------------------------------------------------------------------

    def loader_workers(self) -> int:
        """Data-loading processes: ``num_workers``, or by default none on a CPU (loading in
        this process) and up to 8 beside a GPU."""
        if self.cfg.num_workers >= 0:
            return self.cfg.num_workers
        return 0 if self.device.type == "cpu" else min(8, max(0, (os.cpu_count() or 1) - 1))

    def _loader(self, dataset: Dataset, sampler: Iterable[int] | None, epoch_len: int = 0) -> DataLoader:
        """Batches of ``dataset``; a training epoch (of ``epoch_len`` samples on this rank; 0:
        validation) drops a last batch of one sample, on which batch normalisation cannot train
        (one sample of the epoch left out)."""
        workers = self.loader_workers()
        return DataLoader(
            dataset,
            batch_size=self.cfg.batch_size,
            sampler=sampler,
            shuffle=False,
            num_workers=workers,
            pin_memory=self.device.type == "cuda",
            collate_fn=self.collate_fn,
            persistent_workers=False,
            drop_last=epoch_len > 1 and epoch_len % self.cfg.batch_size == 1,
        )

    # --- epochs ------------------------------------------------------------------------

    def train_epoch(self) -> dict[str, float]:
        """One pass (or ``max_steps_per_epoch`` steps) over the training set (this rank's shard).

        Returns the mean losses over the epoch's samples (of all ranks) and ``samples_per_s``,
        the samples of all ranks per second of the slowest.
        """
        cfg = self.cfg
        n = len(self.train_set)  # type: ignore[arg-type]
        per_rank = n // self.world_size
        steps_total = math.ceil(per_rank / cfg.batch_size)
        if cfg.max_steps_per_epoch:
            steps_total = min(steps_total, cfg.max_steps_per_epoch)
        start = self.step_in_epoch
        sampler = _EpochSampler(n, cfg.seed, self.epoch, start * cfg.batch_size, self.world_size,
                                self.rank)
        self.task.set_mode(True)
        sums: dict[str, float] = {}
        count = 0
        bar = progress_bar(
            total=steps_total, initial=start, desc=f"epoch {self.epoch + 1}/{cfg.epochs}",
            disable=not (cfg.progress and self.is_main), leave=False, unit="step",
        )
        t0 = time.perf_counter()
        self.task._net = self.ddp  # the training forward goes through DDP (None: the model)
        try:
            with bar:
                for raw in self._loader(self.train_set, sampler, per_rank):
                    if self.step_in_epoch >= steps_total:
                        break
                    batch = self.task.prepare_batch(raw, True, self.rng)
                    with self.autocast():
                        losses = self.task.losses(batch, True, self.rng)
                    self.step(losses)
                    size = self.task.batch_size(batch)
                    values = {k: float(v.detach()) for k, v in losses.items()}
                    for k, v in values.items():
                        sums[k] = sums.get(k, 0.0) + v * size
                    count += size
                    self.step_in_epoch += 1
                    self.global_step += 1
                    if self.global_step % cfg.log_every == 0:
                        self.log(values, "train", self.global_step)  # rank 0's batch
                    bar.update(1)
                    bar.set_postfix(loss=f"{values['loss']:.4g}")
                    if cfg.checkpoint_every and self.step_in_epoch % cfg.checkpoint_every == 0:
                        self.save_resume()
        finally:
            self.task._net = None
        elapsed = time.perf_counter() - t0
        if self.dist:
            self.dist.sync_buffers(self.task.model)  # batch-norm statistics: rank 0's, as DDP's
            parts = self.dist.all_gather_object((sums, count, elapsed))
            out = _merge_sums([(s, c) for s, c, _ in parts])
            count, elapsed = sum(c for _, c, _ in parts), max(e for _, _, e in parts)
        else:
            out = {k: v / max(count, 1) for k, v in sums.items()}
        out["samples_per_s"] = count / elapsed if elapsed > 0 else 0.0
        return out

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Mean losses over the validation set, with a fixed-seed RNG (so it is repeatable).

        Data-parallel, each rank validates every ``world_size``-th sample (from its rank on) and
        the sums are gathered: every rank returns the same numbers.
        """
        if self.val_set is None:
            return {}
        self.task.set_mode(False)
        rng = torch.Generator(device=self.device).manual_seed(self.cfg.seed + 7919)
        sums: dict[str, float] = {}
        count = 0
        shard = range(self.rank, len(self.val_set), self.world_size) if self.dist else None  # type: ignore[arg-type]
        loader = self._loader(self.val_set, shard)
        show = self.cfg.progress and self.is_main
        for raw in progress_bar(loader, desc="validate", disable=not show, leave=False):
            batch = self.task.prepare_batch(raw, False, rng)
            with self.autocast():
                losses = self.task.losses(batch, False, rng)
            size = self.task.batch_size(batch)
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v) * size
            count += size
        if self.dist:
            return _merge_sums(self.dist.all_gather_object((sums, count)))
        return {k: v / max(count, 1) for k, v in sums.items()}

    def fit(self, resume: bool = False) -> FitResult:
        """Train until ``epochs`` or early stopping; ``resume`` continues from ``resume.pt``.

        Data-parallel, every rank calls it; rank 0 writes the files, and all return once they
        are written.
        """
        if self.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        if resume:
            self.load_resume()
        if (self.is_main and self.val_set is None and self.cfg.val_fraction > 0
                and not self.finished):
            warnings.warn(
                "no validation set: early stopping and the best checkpoint follow the "
                "training loss",
                stacklevel=2,
            )
        cfg = self.cfg
        if self.dist:  # same weights on every rank (it broadcasts rank 0's), gradients averaged
            self.ddp = DistributedDataParallel(
                self.task.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        try:
            while not self.finished and self.epoch < cfg.epochs:
                train_metrics = self.train_epoch()
                val_metrics = self.validate()
                monitored = val_metrics.get("loss", train_metrics["loss"])
                metrics = {"epoch": float(self.epoch), "step": float(self.global_step)}
                metrics.update({f"train_{k}": v for k, v in train_metrics.items()})
                metrics.update({f"val_{k}": v for k, v in val_metrics.items()})
                self.log(val_metrics, "val", self.global_step)
                speed = {"samples_per_s": train_metrics["samples_per_s"]}
                self.log(speed, "train", self.global_step)
                improved = monitored < self.best - cfg.min_delta  # the same on every rank
                if improved:
                    self.best, self.best_epoch, self.bad_epochs = monitored, self.epoch, 0
                    if self.is_main:
                        self.task.save_best(self.out_dir)
                else:
                    self.bad_epochs += 1
                self.task.set_mode(False)
                self.history.append(metrics)
                if self.is_main:
                    self.task.on_epoch_end(self, self.epoch, metrics)
                    with (self.out_dir / "metrics.jsonl").open("a") as f:
                        f.write(json.dumps(metrics) + "\n")
                    log.info(
                        "epoch %d: train loss %.5g, val loss %s%s", self.epoch + 1,
                        train_metrics["loss"],
                        f"{val_metrics['loss']:.5g}" if val_metrics else "-",
                        " (best)" if improved else "",
                    )
                self.epoch += 1
                self.step_in_epoch = 0
                if cfg.patience and self.bad_epochs >= cfg.patience:
                    self.stopped_early = True
                    if self.is_main:
                        log.info("early stop: %d epochs without improvement", self.bad_epochs)
                self.finished = self.stopped_early or self.epoch >= cfg.epochs
                self.save_resume()
            if self.dist:
                self.dist.barrier()  # rank 0's files are complete when any rank returns
        finally:
            # let the wrapper, and with it the process group's last reference, go now: one
            # left for the interpreter's exit can abort the process (gloo's threads)
            self.ddp = None
            if self._writer is not None:
                self._writer.close()
                self._writer = None
        return FitResult(
            self.best, self.best_epoch, self.epoch, self.stopped_early, list(self.history)
        )

    # --- resume ------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (data-parallel: a collective, every rank calls it;
        ``rank_rng`` holds each rank's RNG states, complete on rank 0)."""
        state = {
            "model": self.task.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scaler": self.scaler.state_dict(),
            "rng": self.rng.get_state(),
            "torch_rng": torch.get_rng_state(),
            "epoch": self.epoch,
            "step_in_epoch": self.step_in_epoch,
            "global_step": self.global_step,
            "best": self.best,
            "best_epoch": self.best_epoch,
            "bad_epochs": self.bad_epochs,
            "finished": self.finished,
            "stopped_early": self.stopped_early,
            "history": self.history,
            "model_name": self.task.model_name,
        }
        if self.dist:
            rngs = {"rng": state["rng"], "torch_rng": state["torch_rng"]}
            state["world_size"] = self.world_size
            state["rank_rng"] = self.dist.gather_object(rngs)
        return state

    def save_resume(self) -> None:
        """Write ``resume.pt`` (atomically; data-parallel: every rank calls it, rank 0 writes)."""
        state = self.state_dict()
        if self.is_main:
            save_resume_state(self.out_dir / RESUME_FILE, state)

    def load_resume(self) -> None:
        """Restore from ``out_dir/resume.pt``.

        A state saved at an epoch's end resumes on any number of ranks (ranks it has no RNG
        state for keep their fresh one); one saved mid-epoch only on as many as saved it, whose
        shards it splits the rest of the epoch into.
        """
        path = self.out_dir / RESUME_FILE
        state = load_resume_state(path)
        if state.get("model_name") != self.task.model_name:
            raise OrchardNavError(
                f"{path}: resume state of a {state.get('model_name')!r} run, "
                f"this is a {self.task.model_name!r} run"
            )
        saved_world = int(state.get("world_size", 1))
        if saved_world != self.world_size and state.get("step_in_epoch") and not state["finished"]:
            raise OrchardNavError(
                f"{path}: saved in the middle of epoch {state['epoch'] + 1} by {saved_world} "
                f"rank(s); resume it on {saved_world} (torchrun --nproc-per-node and --nnodes), "
                f"not {self.world_size}"
            )
        rngs: dict[str, Any] | None = {"rng": state.get("rng"), "torch_rng": state.get("torch_rng")}
        if self.rank > 0:
            ranks = state.get("rank_rng") or []
            rngs = ranks[self.rank] if saved_world == self.world_size and self.rank < len(ranks) else None
        try:
            self.task.model.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError, KeyError) as exc:
            raise OrchardNavError(f"{path}: does not fit this model/config ({exc})") from exc
        try:
            self.scaler.load_state_dict(state["scaler"])
            if rngs is not None:
                self.rng.set_state(rngs["rng"])
                torch.set_rng_state(rngs["torch_rng"])
        except (RuntimeError, KeyError, TypeError) as exc:
            raise OrchardNavError(f"{path}: unusable RNG/scaler state ({exc})") from exc
        for key in ("epoch", "step_in_epoch", "global_step", "best", "best_epoch",
                    "bad_epochs", "finished", "stopped_early", "history"):
            setattr(self, key, state[key])
        if not self.is_main:
            return
        if self.finished:
            log.info("%s: run already finished (epoch %d); nothing to resume", path, self.epoch)
        else:
            log.info("resuming at epoch %d, step %d", self.epoch + 1, self.step_in_epoch)
        # metrics.jsonl may hold epochs after the saved state (killed between writes): trim.
        metrics = self.out_dir / "metrics.jsonl"
        if metrics.is_file():
            metrics.write_text("".join(json.dumps(m) + "\n" for m in self.history))
