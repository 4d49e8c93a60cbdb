"""Fit the latent policy on the pilot's demonstrations through a frozen VAE encoder.

``train_policy(vae_run, data, out)`` → a run folder whose ``model.safetensors`` is the whole
`VAEController` (the VAE run's encoder, untouched, + the fitted policy + the state
normalisation), so ``load_controller(out)`` flies without the VAE run.

Two paths, same loss (MSE to the pilot's command, paper Eq. 2):

* ``precompute_latents=True`` (default, fast): the encoder is frozen, so μ and log σ² are
  computed once for every demonstration frame and for its mirror image; each step then draws
  the flip per sample, mirrors the state, negates the command and samples z ~ N(μ, σ²)
  (the authors sampled z in policy training). Colour jitter is not applied on this path.
* ``precompute_latents=False``: every step augments the frames fully (jitter + flip) and runs
  the frozen encoder on them.

At validation and at inference the latent is μ.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from orchardnav.config import to_dict
from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.data.torch import Demonstrations, TickFrames
from orchardnav.errors import OrchardNavError
from orchardnav.keys import PILOT, STATE_FLIP_SIGN
from orchardnav.models.checkpoint import WEIGHTS_FILE, Provenance, RunConfig, save_weights
from orchardnav.models.policy import LatentPolicy, PolicyConfig, policy_loss
from orchardnav.models.registry import load_model
from orchardnav.models.vae import VAE, reparameterize, to_model_range
from orchardnav.models.vae_controller import NAME, VAEController, VAEControllerConfig
from orchardnav.paths import stored_path
from orchardnav.progress import progress_bar
from orchardnav.train.common import (
    check_selection,
    finish_run,
    load_demonstrations,
    open_dataset,
    run_folder_guard,
    split,
    start_run,
)
from orchardnav.train.trainer import Trainer, TrainerConfig, TrainTask, amp_dtype, resolve_device

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PolicyTrainConfig:
    """How to fit the latent policy; the defaults are the paper's / the authors'."""

    model: PolicyConfig = field(default_factory=PolicyConfig)
    """Policy sizes; ``latent_dim`` is taken from the VAE run."""
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    """Optimiser, schedule, early stopping, device."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    """Augmentation of the demonstration frames (only ``flip_p`` on the precomputed path)."""
    sample_latent: bool = True
    """Train on z ~ N(μ, σ²) rather than μ (the authors sampled)."""
    precompute_latents: bool = True
    """Encode every frame (and its mirror) once, then train the MLP on latents (fast path)."""
    controlled_by: str = PILOT
    """Ticks to learn from: ``pilot`` (the paper: only the pilot's), ``agent`` or ``all``."""
    label: str = "pilot_command"
    """Target column: ``pilot_command`` (the pilot's own, also where a demonstration was
    perturbed) or ``command`` (what flew)."""
    intervention_weight: float = 1.0
    """Loss weight of the pilot's ticks of iterations ≥ 1 (the take-overs) against iteration
    0's demonstrations (paper: 1, unweighted). Precomputed-latent path only."""
    shuffle_commands: bool = False
    """Control experiment: permute the training commands across samples, with random signs
    (breaks the link between frame and command; see `shuffled_commands`)."""

    def __post_init__(self) -> None:
        check_selection(self.controlled_by, self.label)
        if not self.intervention_weight > 0:
            raise ValueError(f"intervention_weight must be > 0, got {self.intervention_weight}")
        if self.intervention_weight != 1.0 and not self.precompute_latents:
            raise ValueError("intervention_weight needs precompute_latents")
        if self.model.history > 1 and not self.precompute_latents:
            raise ValueError("a policy with a memory (model.history > 1) needs precompute_latents")


class LatentBatch(NamedTuple):
    """A prepared policy batch."""

    mu: torch.Tensor
    """(B, H·L) posterior mean of each (possibly mirrored) frame and its remembered ones."""
    logvar: torch.Tensor
    """(B, H·L) posterior log variance."""
    state: torch.Tensor
    """(B, 6) raw state, mirrored where the frame is."""
    command: torch.Tensor
    """(B,) target command, negated where the frame is mirrored."""
    weight: torch.Tensor | None = None
    """(B,) loss weight of each sample (None: all 1)."""


class LatentSet(Dataset):
    """Precomputed latents of the frames and their mirrors, with states, commands and weights.

    Items: (mu (V, H·L), logvar (V, H·L), state (6,), command (), weight ()) with V = 2
    (original, mirror) or 1 (original only), H the policy's ``history`` latents stacked.
    """

    def __init__(self, mu, logvar, states, commands, weights=None) -> None:
        self.mu, self.logvar, self.states, self.commands = mu, logvar, states, commands
        self.weights = torch.ones(len(commands)) if weights is None else weights

    def __len__(self) -> int:
        return self.states.shape[0]

    def __getitem__(self, i: int):
        return self.mu[i], self.logvar[i], self.states[i], self.commands[i], self.weights[i]


@torch.no_grad()
def encode_frames(
    encoder: torch.nn.Module,
    frames: Dataset,
    device: torch.device,
    mirror: bool,
    batch_size: int = 256,
    num_workers: int = 0,
    amp: torch.dtype | None = None,
    progress: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """μ, log σ² (M, V, L) of every frame of ``frames`` (items uint8 (3, S, S)), V = 2 with its
    mirror image when ``mirror``, else 1."""
    encoder.eval()
    mus, logvars = [], []
    loader = DataLoader(frames, batch_size=batch_size, shuffle=False, num_workers=num_workers,
                        pin_memory=device.type == "cuda")
    for images in progress_bar(loader, desc="encode", disable=not progress, leave=False):
        x = to_model_range(images.to(device, non_blocking=True))  # (B, 3, S, S)
        views = [x, x.flip(-1)] if mirror else [x]
        with torch.autocast(device.type, dtype=amp) if amp else _null():
            out = [encoder(v) for v in views]
        mus.append(torch.stack([m.float() for m, _ in out], dim=1).cpu())  # (B, V, L)
        logvars.append(torch.stack([lv.float() for _, lv in out], dim=1).cpu())
    if not mus:
        return torch.zeros(0, 1 + mirror, 0), torch.zeros(0, 1 + mirror, 0)
    return torch.cat(mus), torch.cat(logvars)


def history_ticks(ticks: np.ndarray, offsets: tuple[int, ...]) -> np.ndarray:
    """(N, H) tick index of each of ``offsets`` ticks before each of (N,) ``ticks`` of one
    episode, the episode's first tick where it starts later."""
    return np.maximum(np.asarray(ticks)[:, None] - np.asarray(offsets)[None, :], 0)


@torch.no_grad()
def encode_demonstrations(
    encoder: torch.nn.Module,
    demos: Demonstrations,
    device: torch.device,
    mirror: bool,
    offsets: tuple[int, ...] = (0,),
    batch_size: int = 256,
    num_workers: int = 0,
    amp: torch.dtype | None = None,
    progress: bool = False,
) -> LatentSet:
    """μ, log σ² of every demonstration frame (and of its mirror image when ``mirror``), with
    those of the frames ``offsets`` ticks earlier in its flight stacked after it, newest first
    (``PolicyConfig.history_offsets``; the earlier frames may be the agent's). Each frame is
    encoded once, however many samples remember it."""
    eids, ticks = demos.sample_ticks()  # (N,), (N,)
    needed = np.zeros((len(ticks), len(offsets)), np.int64)  # (N, H) row of each frame in `frames`
    selection, start = [], 0
    for eid in dict.fromkeys(eids.tolist()):  # the episodes, in sample order
        mine = np.flatnonzero(eids == eid)
        past = history_ticks(ticks[mine], offsets)  # (n, H)
        unique = np.unique(past)
        selection.append((int(eid), unique))
        needed[mine] = start + np.searchsorted(unique, past)
        start += len(unique)
    frames = TickFrames(demos.ds, selection, demos.size, demos.cache.dir.parent)
    mu, logvar = encode_frames(encoder, frames, device, mirror, batch_size, num_workers, amp, progress)
    idx = torch.from_numpy(needed)  # (N, H)
    n, h = idx.shape

    def stacked(t: torch.Tensor) -> torch.Tensor:  # (M, V, L) → (N, V, H·L)
        return t[idx.reshape(-1)].reshape(n, h, t.shape[1], -1).transpose(1, 2).reshape(n, t.shape[1], -1)

    return LatentSet(stacked(mu), stacked(logvar), demos.states.float(), demos.commands.float())


def shuffled_commands(commands: torch.Tensor, seed: int) -> torch.Tensor:
    """The commands (N,) permuted across samples and given random signs, for a control policy.

    A permutation alone leaves a link: the mirror flip negates the label of a mirrored frame,
    so with a nonzero mean command the policy learns to tell mirrored frames from original
    ones, and a simulated drone that holds a crab angle against a constant side drift sees
    mostly "original" frames yawed one way. Random signs make the labels' mean zero for both.
    """
    g = torch.Generator().manual_seed(seed)
    perm = torch.randperm(len(commands), generator=g)
    signs = torch.randint(0, 2, (len(commands),), generator=g).to(commands.dtype) * 2 - 1
    return commands[perm] * signs


def _null():
    import contextlib

    return contextlib.nullcontext()


class PolicyTask(TrainTask):
    """The policy's hooks; ``model`` is the whole controller, only its policy is trained."""

    model_name = NAME

    def __init__(self, model: VAEController, cfg: PolicyTrainConfig) -> None:
        self.model = model
        self.cfg = cfg
        self.convolutional = not cfg.precompute_latents  # else an MLP on stored latents
        for p in model.encoder.parameters():
            p.requires_grad_(False)

    def trainable_parameters(self):
        return list(self.model.policy.parameters())

    def set_mode(self, train: bool) -> None:
        self.model.eval()  # the encoder stays in eval mode: frozen batch-norm statistics
        self.model.policy.train(train)

    def prepare_batch(self, batch: Any, train: bool, rng: torch.Generator) -> LatentBatch:
        device = self.model.device
        if self.cfg.precompute_latents:
            mu, logvar, state, command, weight = (t.to(device, non_blocking=True) for t in batch)
            b, views = mu.shape[0], mu.shape[1]
            if train and views == 2 and self.cfg.augment.flip_p > 0:
                flip = torch.rand(b, generator=rng, device=rng.device).to(device)
                flip = flip < self.cfg.augment.flip_p  # (B,)
            else:
                flip = torch.zeros(b, dtype=torch.bool, device=device)
            pick = flip.long().view(b, 1, 1).expand(b, 1, mu.shape[2])
            mu = mu.gather(1, pick).squeeze(1)  # (B, L)
            logvar = logvar.gather(1, pick).squeeze(1)
            sign = torch.tensor(STATE_FLIP_SIGN, dtype=state.dtype, device=device)
            state = torch.where(flip.view(b, 1), state * sign, state)
            command = torch.where(flip, -command, command)
            unweighted = self.cfg.intervention_weight == 1.0  # the paper's plain mean
            return LatentBatch(mu, logvar, state, command, None if unweighted else weight)
        image = batch.image.to(device, non_blocking=True)
        state = batch.state.to(device, non_blocking=True)
        command = batch.command.to(device, non_blocking=True)
        if train:
            x, state, command = augment_batch(image, state, command, self.cfg.augment, rng)
        else:
            x = image.float() / 255.0
        with torch.no_grad():
            mu, logvar = self.model.encoder(to_model_range(x))
        return LatentBatch(mu.float(), logvar.float(), state, command)

    def losses(self, batch: LatentBatch, train: bool, rng: torch.Generator) -> dict:
        z = batch.mu
        if train and self.cfg.sample_latent:
            z = reparameterize(batch.mu, batch.logvar, rng)
        if train:  # each member on its own; validation scores the mean, which is what flies
            return policy_loss(self.model.policy.member_commands(z, batch.state), batch.command,
                               batch.weight)
        return policy_loss(self.model.policy(z, batch.state), batch.command)

    def save_best(self, out_dir: Path) -> None:
        save_weights(self.model, out_dir / WEIGHTS_FILE, self.model_name)


@run_folder_guard
def train_policy(
    vae_run: str | Path,
    data: Any,
    out_dir: str | Path,
    cfg: PolicyTrainConfig | None = None,
    max_iteration: int | None = None,
    episodes: list[int] | None = None,
    resume: bool = False,
    cache_dir: str | Path | None = None,
) -> Path:
    """Fit the latent policy on the demonstrations in ``data`` through ``vae_run``'s encoder.

    Args:
        vae_run: a ``train vae`` run folder.
        data: a flight dataset path or `FlightDataset`.
        out_dir: the run folder to write (or to resume).
        cfg: settings (default: the paper's).
        max_iteration: use demonstrations of imitation iterations ≤ this (default all).
        episodes: episode ids to use (default all); split by episode into train/val.
        resume: continue a killed run in ``out_dir`` where it stopped.
        cache_dir: where the resized-frame cache lives (default inside the dataset).

    Returns:
        ``out_dir``; ``load_controller(out_dir)`` gives the controller with the lowest
        validation loss.
    """
    cfg = cfg or PolicyTrainConfig()
    out_dir = Path(out_dir)
    tcfg = cfg.trainer
    device = resolve_device(tcfg.device)
    vae: VAE = load_model(vae_run, model="vae", device=str(device))
    policy_cfg = dataclasses.replace(cfg.model, latent_dim=vae.cfg.latent_dim)
    cfg = dataclasses.replace(cfg, model=policy_cfg)
    ctrl_cfg = VAEControllerConfig(vae.cfg, policy_cfg)
    run_cfg = RunConfig(
        NAME, to_dict(ctrl_cfg), to_dict(cfg),
        extra={"vae_run": stored_path(vae_run, out_dir), "max_iteration": max_iteration},
    )
    ds = open_dataset(data)
    if resume:
        prov = start_run(out_dir, run_cfg, cfg, Provenance(), resume=True)
        train_ids, val_ids = list(prov.train_episodes), list(prov.val_episodes)
        max_iteration = prov.max_iteration
    else:
        train_ids, val_ids = split(ds, tcfg.val_fraction, tcfg.seed, episodes, cfg.controlled_by,
                                   cfg.label, max_iteration)
        prov = Provenance(
            dataset=str(Path(ds.root).resolve()), train_episodes=tuple(train_ids),
            val_episodes=tuple(val_ids), parent=str(Path(vae_run).resolve()),
            max_iteration=max_iteration,
        )
        prov = start_run(out_dir, run_cfg, cfg, prov, resume=False)

    sel = (cfg.controlled_by, cfg.label, vae.cfg.image_size, max_iteration, cache_dir,
           tcfg.progress)
    train_demos = load_demonstrations(ds, train_ids, *sel)
    val_demos = load_demonstrations(ds, val_ids, *sel) if val_ids else None
    if len(train_demos) == 0:
        raise OrchardNavError(
            f"{ds.root}: no {cfg.controlled_by} demonstrations in the training episodes "
            f"{train_ids} (max_iteration={max_iteration})"
        )
    prov = dataclasses.replace(prov, n_train=len(train_demos), n_val=len(val_demos or ()))
    finish_run(out_dir, prov)
    log.info("policy: %d training demonstrations, %d validation", prov.n_train, prov.n_val)

    torch.manual_seed(tcfg.seed)
    ctrl = VAEController.from_parts(vae, LatentPolicy(policy_cfg)).to(device)
    mirror = cfg.augment.flip_p > 0
    ctrl.policy.normalizer.fit(train_demos.states, mirror=mirror)

    train_set: Dataset = train_demos
    val_set: Dataset | None = val_demos
    if cfg.precompute_latents:
        # on a CPU the latents stay float32 unless asked: the flying controller encodes in it
        amp = amp_dtype(device, tcfg.amp, convolutional=False)
        workers = max(tcfg.num_workers, 0)
        offsets = policy_cfg.history_offsets
        train_set = encode_demonstrations(ctrl.encoder, train_demos, device, mirror, offsets,
                                          num_workers=workers, amp=amp, progress=tcfg.progress)
        if val_demos is not None and len(val_demos):
            val_set = encode_demonstrations(ctrl.encoder, val_demos, device, False, offsets,
                                            num_workers=workers, amp=amp, progress=tcfg.progress)
    if cfg.intervention_weight != 1.0 and isinstance(train_set, LatentSet):
        later = train_demos.iterations > 0  # (N,) the take-overs of iterations ≥ 1
        train_set.weights = torch.where(later, cfg.intervention_weight, 1.0).float()
        log.info("policy: %d take-over ticks weighted %g", int(later.sum()), cfg.intervention_weight)
    if cfg.shuffle_commands:
        labelled = train_set if isinstance(train_set, LatentSet) else train_demos
        labelled.commands = shuffled_commands(labelled.commands, tcfg.seed + 1)
    task = PolicyTask(ctrl, cfg)
    Trainer(task, tcfg, train_set, val_set, out_dir).fit(resume=resume)
    return out_dir
