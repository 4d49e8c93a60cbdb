"""Shared set-up of a training run: the dataset, the episode split, the demonstrations, the run
folder, resume."""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import logging
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from orchardnav.config import from_dict, to_dict
from orchardnav.data.reader import FlightDataset
from orchardnav.data.torch import Demonstrations, split_episodes
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT
from orchardnav.lock import LOCK_NAME, FolderLock
from orchardnav.models.checkpoint import (
    CONFIG_FILE,
    RESUME_FILE,
    WEIGHTS_FILE,
    Provenance,
    RunConfig,
    git_commit,
    read_provenance,
    read_run_config,
    utc_now,
    write_provenance,
    write_run_config,
)
from orchardnav.paths import make_folder

log = logging.getLogger(__name__)

HARDWARE_FIELDS = ("device", "amp", "channels_last", "num_workers", "progress", "dist_backend")
"""TrainerConfig fields a resumed run may change (it may resume on another machine)."""
ALL = "all"
"""``controlled_by`` value that takes every tick, whoever flew it."""
SELECTIONS: tuple[str, ...] = (PILOT, AGENT, ALL)
"""``controlled_by`` values: the ticks a controller learns from."""
LABELS: tuple[str, ...] = ("command", "pilot_command")
"""Target columns: ``pilot_command`` (the pilot's own, also where a demonstration was
perturbed) or ``command`` (what flew)."""


def open_dataset(data: Any) -> Any:
    """A `FlightDataset` from a path, or ``data`` itself if it already is one."""

    if isinstance(data, FlightDataset):
        return data
    return FlightDataset(Path(data))


def count_samples(
    ds: Any, ids: list[int], controlled_by: str = ALL, label: str = "command",
    max_iteration: int | None = None,
) -> int:
    """How many ticks of episodes ``ids`` a fit would learn from (read from the tick tables,
    no frames): those flown by ``controlled_by`` (`ALL`: every tick) in iterations ≤
    ``max_iteration`` with a finite ``label``."""
    if not ids:
        return 0
    if controlled_by == ALL and max_iteration is None:
        return sum(ds.episode(e).n_ticks for e in ids)
    n = 0
    selection = ds.select_mask(controlled_by=None if controlled_by == ALL else controlled_by,
                               max_iteration=max_iteration, episodes=ids)
    for eid, ii in selection:
        n += int(np.isfinite(ds.episode_ticks(eid)[label].to_numpy()[ii]).sum())
    return n


def split(
    ds: Any,
    val_fraction: float,
    seed: int,
    episodes: Any = None,
    controlled_by: str = ALL,
    label: str = "command",
    max_iteration: int | None = None,
) -> tuple[list, list]:
    """Train/validation episode ids (by episode, never by tick: neighbours are near copies).

    Checked before a run folder is made: the training episodes must hold something to learn
    from (ticks of ``controlled_by`` in iterations ≤ ``max_iteration``; `ALL`: every tick).
    When the hold-out takes all of them the error says to pass ``--val-fraction 0``; a
    validation set without any only warns (the fit runs without validation).
    """
    check_selection(controlled_by, label)
    train, val = split_episodes(ds, val_fraction=val_fraction, seed=seed, episodes=episodes)
    what = "frames" if controlled_by == ALL else f"{controlled_by} demonstrations"
    if max_iteration is not None:
        what += f" of iterations ≤ {max_iteration}"
    if not train and not val:
        chosen = "" if episodes is None else " among the chosen episodes"
        raise OrchardNavError(f"{ds.root}: no episodes to train on{chosen} (an empty dataset)")
    n_train = count_samples(ds, train, controlled_by, label, max_iteration)
    n_val = count_samples(ds, val, controlled_by, label, max_iteration)
    if n_train == 0 and n_val == 0:
        raise OrchardNavError(f"{ds.root}: no {what} in episodes {sorted(train + val)}")
    if n_train == 0:
        raise OrchardNavError(
            f"{ds.root}: the validation hold-out (val_fraction {val_fraction:g}: episodes {val}) "
            f"takes all {n_val} {what}, leaving none to train on; pass --val-fraction 0 to "
            f"train on every episode"
        )
    if val and n_val == 0:
        log.warning("%s: the validation episodes %s hold no %s, so the fit runs without "
                    "validation; pass --val-fraction 0 to say so", ds.root, val, what)
    return train, val


def check_selection(controlled_by: str, label: str) -> None:
    """Refuse a ``controlled_by`` outside `SELECTIONS` or a ``label`` outside `LABELS`."""
    if controlled_by not in SELECTIONS:
        raise ValueError(f"controlled_by must be 'pilot', 'agent' or 'all', got {controlled_by!r}")
    if label not in LABELS:
        raise ValueError(f"label must be one of {LABELS}, got {label!r}")


def load_demonstrations(
    ds: Any,
    ids: list[int],
    controlled_by: str,
    label: str,
    size: int,
    max_iteration: int | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = False,
) -> Any:
    """The `Demonstrations` (frame, state, command) of episodes ``ids`` of ``ds``.

    Args:
        ds: a `FlightDataset`.
        ids: episode ids to read.
        controlled_by: ticks to keep, one of `SELECTIONS` (``all``: every tick).
        label: the target column, one of `LABELS`.
        size: side of the frames, px (resized into the dataset's frame cache).
        max_iteration: keep ticks of imitation iterations ≤ this (None: all).
        cache_dir: where the resized-frame cache lives (None: inside the dataset).
        progress: show a progress bar while the cache fills.
    """

    check_selection(controlled_by, label)
    return Demonstrations(
        ds,
        ids,
        size=size,
        controlled_by=None if controlled_by == ALL else controlled_by,
        max_iteration=max_iteration,
        label=label,
        cache_dir=cache_dir,
        progress=progress,
    )


class _RunFolder:
    """What one training call did to its run folder: locked it, created it or entries in it."""

    def __init__(self) -> None:
        self.lock: FolderLock | None = None
        self.folder: Path | None = None
        self.fresh = False  # a fresh start (a resumed run's folder is never cleaned up)
        self.created = False  # this call made the folder
        self.before: set[str] = set()  # entries that were there before this call wrote any

    def open(self, out_dir: Path, fresh: bool) -> None:
        """Create ``out_dir`` if need be and lock it, before anything is written into it."""
        created = out_dir in make_folder(out_dir, "run folder", "--out")
        had_lock = (out_dir / LOCK_NAME).exists()
        lock = FolderLock(out_dir, "run")
        try:
            lock.acquire()
        except OrchardNavError:
            if created:  # nobody else holds a lock in a folder made a moment ago by this call
                shutil.rmtree(out_dir, ignore_errors=True)
            raise
        self.lock, self.folder, self.fresh, self.created = lock, out_dir, fresh, created
        self.before = {p.name for p in out_dir.iterdir()}
        if not had_lock:
            self.before.discard(LOCK_NAME)

    def undo(self) -> None:
        """After a failed fresh start, before its first checkpoint: remove what it created."""
        folder = self.folder
        if folder is None or not self.fresh:
            return
        if (folder / RESUME_FILE).exists() or (folder / WEIGHTS_FILE).exists():
            return  # a result exists: keep it (a resumable or finished run)
        if self.created:
            shutil.rmtree(folder, ignore_errors=True)
            return
        for entry in folder.iterdir():
            if entry.name in self.before:
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)

    def release(self) -> None:
        """Give up the lock (the lock file stays, as every `FolderLock`'s does)."""
        if self.lock is not None:
            self.lock.release()


_RUN: contextvars.ContextVar[_RunFolder | None] = contextvars.ContextVar("run_folder", default=None)
_Fn = TypeVar("_Fn", bound=Callable[..., Any])


def run_folder_guard(fn: _Fn) -> _Fn:
    """Decorate a train function: `start_run` locks its run folder for as long as it trains,
    and a call that fails before its first checkpoint removes what it created, so neither a
    fresh start nor ``--resume`` is then refused over a folder holding no result."""

    @functools.wraps(fn)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        run = _RunFolder()
        token = _RUN.set(run)
        try:
            return fn(*args, **kwargs)
        except BaseException:
            run.undo()  # still holding the lock: nobody else writes there meanwhile
            raise
        finally:
            run.release()
            _RUN.reset(token)

    return guarded  # type: ignore[return-value]


def _comparable(train_cfg: Any) -> dict[str, Any]:
    data = to_dict(train_cfg)
    for key in HARDWARE_FIELDS:
        data.get("trainer", {}).pop(key, None)
    return data


def start_run(
    out_dir: Path,
    run_cfg: RunConfig,
    train_cfg: Any,
    provenance: Provenance,
    resume: bool,
) -> Provenance:
    """Create the run folder (or check the one being resumed); returns its provenance.

    Call it once the data has been checked. A fresh run refuses a folder that already holds
    a run (no silent overwrite). A resumed run must have been started with the same model and
    training config (hardware fields aside) and keeps the episode split it was started with.
    Inside a `run_folder_guard`-decorated function the folder is locked (``FolderLock``)
    before anything is written, until the function returns.
    """
    run = _RUN.get()
    if out_dir.exists() and not out_dir.is_dir():
        raise OrchardNavError(f"{out_dir}: not a directory (a run folder is)")
    if resume:
        if not (out_dir / RESUME_FILE).is_file():
            raise OrchardNavError(f"{out_dir}: nothing to resume (no {RESUME_FILE})")
        if run is not None:
            run.open(out_dir, fresh=False)
        old = read_run_config(out_dir, run_cfg.model)
        old_train = from_dict(type(train_cfg), old.train)
        if _comparable(old_train) != _comparable(train_cfg) or old.model_config != (
            run_cfg.model_config
        ):
            raise OrchardNavError(
                f"{out_dir}: the run was started with another config; resume it without "
                f"changing settings (see {out_dir / CONFIG_FILE})"
            )
        return read_provenance(out_dir)
    if (out_dir / CONFIG_FILE).exists():
        raise OrchardNavError(
            f"{out_dir}: already holds a run; pass --resume to continue it or pick another --out"
        )
    if run is not None:
        run.open(out_dir, fresh=True)
        if (out_dir / CONFIG_FILE).exists():  # started by another process meanwhile
            raise OrchardNavError(
                f"{out_dir}: already holds a run; pass --resume to continue it or pick another --out"
            )
    else:
        out_dir.mkdir(parents=True, exist_ok=True)
    provenance = dataclasses.replace(provenance, git_commit=git_commit(), created=utc_now())
    write_run_config(out_dir, run_cfg)
    write_provenance(out_dir, provenance)
    return provenance


def finish_run(out_dir: Path, provenance: Provenance) -> None:
    """Rewrite the provenance (sample counts known only once the data was read)."""
    write_provenance(out_dir, provenance)
