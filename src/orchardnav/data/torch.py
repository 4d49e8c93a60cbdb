"""Torch datasets over a flight dataset: demonstrations (image, state, command) and frames.

Frames are resized once into a memory-mapped cache (``orchardnav.data.cache``), so a sample
costs a copy of 3×size×size bytes; augmentation runs batched afterwards
(``orchardnav.data.augment``), on whatever device training uses.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch.utils.data import Dataset

from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.data.cache import FrameCache
from orchardnav.data.reader import FlightDataset
from orchardnav.errors import OrchardNavError
from orchardnav.keys import PILOT, STATE_NAMES


class Sample(NamedTuple):
    """One demonstration; batched by the default collate into the same type."""

    image: torch.Tensor
    """Camera frame, uint8 (3, size, size) RGB ((B, 3, size, size) batched)."""
    state: torch.Tensor
    """Policy state, float32 (6,) as ``STATE_NAMES`` ((B, 6) batched)."""
    command: torch.Tensor
    """Normalised yaw-rate label, float32 scalar ((B,) batched); + turns left."""


def split_episodes(
    ds: FlightDataset,
    val_fraction: float = 0.1,
    seed: int = 0,
    episodes: Iterable[int] | None = None,
) -> tuple[list[int], list[int]]:
    """Split episodes (not ticks: neighbouring frames are near copies) into train and val.

    Args:
        ds: the dataset.
        val_fraction: share of episodes for validation, in [0, 1).
        seed: seed of the shuffle; the same seed and episodes give the same split.
        episodes: the episodes to split (default all).

    Returns:
        (train episode ids, validation episode ids), each ascending. With two episodes or
        more and ``val_fraction > 0`` each side gets at least one.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise OrchardNavError(f"val_fraction must be in [0, 1), got {val_fraction}")
    ids = sorted(ds.episode_ids if episodes is None else {ds.episode(e).id for e in episodes})
    n_val = int(round(val_fraction * len(ids)))
    if val_fraction > 0 and len(ids) >= 2:
        n_val = min(max(n_val, 1), len(ids) - 1)
    order = np.random.default_rng(seed).permutation(len(ids))
    val = sorted(ids[i] for i in order[:n_val])
    train = sorted(ids[i] for i in order[n_val:])
    return train, val


class _CachedFrames(Dataset):
    """Base: a list of (episode, tick) read from the resized-frame cache."""

    def __init__(
        self,
        ds: FlightDataset,
        selection: list[tuple[int, np.ndarray]],
        size: int,
        cache_dir: str | Path | None,
        progress: bool,
    ) -> None:
        self.ds = ds
        self.size = size
        selection = [(e, ii) for e, ii in selection if len(ii)]
        self.episode_ids = [e for e, _ in selection]
        self.cache = FrameCache(ds, size=size, cache_dir=cache_dir, progress=progress)
        self.cache.ensure(self.episode_ids)
        self._slot = np.concatenate(
            [np.full(len(ii), k, np.int32) for k, (_, ii) in enumerate(selection)]
        ) if selection else np.zeros(0, np.int32)
        self._tick = np.concatenate([ii for _, ii in selection]) if selection else np.zeros(
            0, np.int64)

    def __len__(self) -> int:
        return len(self._tick)

    def _check(self, i: int) -> int:
        n = len(self._tick)
        if not -n <= i < n:
            raise IndexError(f"index {i} out of range for {n} samples")
        return i % n

    def _image(self, i: int) -> torch.Tensor:
        frames = self.cache.frames(self.episode_ids[self._slot[i]])
        return torch.from_numpy(np.array(frames[self._tick[i]]))  # (3, size, size) uint8

    def index(self, i: int) -> tuple[int, int]:
        """Sample ``i`` as (episode id, tick index)."""
        i = self._check(i)
        return self.episode_ids[self._slot[i]], int(self._tick[i])

    def sample_ticks(self) -> tuple[np.ndarray, np.ndarray]:
        """Every sample's (episode id (N,), tick index (N,)), in sample order."""
        ids = np.asarray(self.episode_ids, dtype=np.int64)
        return ids[self._slot] if len(ids) else np.zeros(0, np.int64), self._tick.astype(np.int64)


class ImageFrames(_CachedFrames):
    """Every frame of the chosen episodes, for fitting the VAE.

    Args:
        ds: the dataset.
        episodes: episode ids (default all).
        size: side of the square frames, px.
        cache_dir: where the resized frames are kept (default inside the dataset).
        progress: show a progress bar while the cache is built.

    Items: uint8 tensor (3, size, size) RGB.
    """

    def __init__(
        self,
        ds: FlightDataset,
        episodes: Sequence[int] | None = None,
        size: int = 128,
        cache_dir: str | Path | None = None,
        progress: bool = True,
    ) -> None:
        super().__init__(ds, ds.select_mask(episodes=episodes), size, cache_dir, progress)

    def __getitem__(self, i: int) -> torch.Tensor:
        return self._image(self._check(i))


class TickFrames(_CachedFrames):
    """The frames of chosen ticks: ``selection`` is [(episode id, tick indices)].

    Items: uint8 tensor (3, size, size) RGB, in the selection's order.
    """

    def __init__(
        self,
        ds: FlightDataset,
        selection: list[tuple[int, np.ndarray]],
        size: int = 128,
        cache_dir: str | Path | None = None,
        progress: bool = False,
    ) -> None:
        super().__init__(ds, selection, size, cache_dir, progress)

    def __getitem__(self, i: int) -> torch.Tensor:
        return self._image(self._check(i))


class Demonstrations(_CachedFrames):
    """Demonstrations (image, state, command) for fitting the policy.

    By default only the pilot's ticks (the paper aggregates the pilot's interventions,
    Sec. 3.2) of every iteration.

    Args:
        ds: the dataset.
        episodes: episode ids (default all).
        size: side of the square frames, px.
        controlled_by: keep ticks flown by ``"pilot"`` (default), ``"agent"``, or ``None``
            for all.
        max_iteration: keep ticks of imitation iterations ≤ this (default all).
        tags: keep episodes carrying all these tags.
        label: ``"command"`` (what flew) or ``"pilot_command"`` (the pilot's command, for
            ticks where it is known; others are dropped).
        cache_dir: where the resized frames are kept (default inside the dataset).
        progress: show a progress bar while the cache is built.

    Items: ``Sample``.
    """

    def __init__(
        self,
        ds: FlightDataset,
        episodes: Sequence[int] | None = None,
        size: int = 128,
        controlled_by: str | None = PILOT,
        max_iteration: int | None = None,
        tags: Sequence[str] | None = None,
        label: str = "command",
        cache_dir: str | Path | None = None,
        progress: bool = True,
    ) -> None:
        if label not in ("command", "pilot_command"):
            raise OrchardNavError(f"label must be 'command' or 'pilot_command', got {label!r}")
        selection = ds.select_mask(controlled_by=controlled_by, max_iteration=max_iteration,
                                   tags=tags, episodes=episodes)
        states, commands, iterations, kept = [], [], [], []
        for eid, ii in selection:
            df = ds.episode_ticks(eid)
            lab = df[label].to_numpy(np.float32)[ii]
            ok = np.isfinite(lab)
            ii = ii[ok]
            kept.append((eid, ii))
            states.append(df[list(STATE_NAMES)].to_numpy(np.float32)[ii])
            commands.append(lab[ok])
            iterations.append(df["iteration"].to_numpy(np.int64)[ii])
        super().__init__(ds, kept, size, cache_dir, progress)
        nonempty = [k for k, (_, ii) in enumerate(kept) if len(ii)]
        self.states = torch.from_numpy(
            np.concatenate([states[k] for k in nonempty]) if nonempty
            else np.zeros((0, len(STATE_NAMES)), np.float32))  # (N, 6)
        self.commands = torch.from_numpy(
            np.concatenate([commands[k] for k in nonempty]) if nonempty
            else np.zeros(0, np.float32))  # (N,)
        self.iterations = torch.from_numpy(
            np.concatenate([iterations[k] for k in nonempty]) if nonempty
            else np.zeros(0, np.int64))  # (N,) imitation iteration of each tick

    def __getitem__(self, i: int) -> Sample:
        i = self._check(i)
        return Sample(self._image(i), self.states[i], self.commands[i])


class AugmentingCollate:
    """A ``collate_fn`` that batches ``Sample``s and augments them where the batch is made.

    For CPU training, so that the loader's workers share the augmentation; on a GPU, collate
    plainly and call ``augment_batch`` on the device instead. Each worker draws from its own
    generator, seeded by ``seed`` and the worker's id.

    Args:
        cfg: augmentation strengths.
        seed: base seed.

    Returns (when called): ``Sample`` with image float32 (B, 3, H, W) in [0, 1].
    """

    def __init__(self, cfg: AugmentConfig, seed: int = 0) -> None:
        self.cfg = cfg
        self.seed = seed
        self._gen: torch.Generator | None = None

    def __call__(self, batch: list[Sample]) -> Sample:
        if self._gen is None:
            info = torch.utils.data.get_worker_info()
            wid = info.id if info is not None else 0
            self._gen = torch.Generator().manual_seed(self.seed * 1000 + wid)
        images = torch.stack([s.image for s in batch])  # (B, 3, H, W) uint8
        states = torch.stack([s.state for s in batch])  # (B, 6)
        commands = torch.stack([s.command for s in batch])  # (B,)
        x, st, cmd = augment_batch(images, states, commands, self.cfg, self._gen)
        return Sample(x, st, cmd)  # type: ignore[arg-type]
