"""Shared set-up of a training run: the dataset, the episode split, the demonstrations, the run
folder, resume."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

from orchardnav.config import from_dict, to_dict
from orchardnav.data.reader import FlightDataset
from orchardnav.data.torch import Demonstrations, split_episodes
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT
from orchardnav.models.checkpoint import (
    CONFIG_FILE,
    RESUME_FILE,
    Provenance,
    RunConfig,
    git_commit,
    read_provenance,
    read_run_config,
    utc_now,
    write_provenance,
    write_run_config,
)

log = logging.getLogger(__name__)

HARDWARE_FIELDS = ("device", "amp", "num_workers", "progress")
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


def split(ds: Any, val_fraction: float, seed: int, episodes: Any = None) -> tuple[list, list]:
    """Train/validation episode ids (by episode, never by tick: neighbours are near copies)."""

    return split_episodes(ds, val_fraction=val_fraction, seed=seed, episodes=episodes)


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

    A fresh run refuses a folder that already holds a run (no silent overwrite). A resumed
    run must have been started with the same model and training config (hardware fields
    aside) and keeps the episode split it was started with.
    """
    if resume:
        if not (out_dir / RESUME_FILE).is_file():
            raise OrchardNavError(f"{out_dir}: nothing to resume (no {RESUME_FILE})")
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
    out_dir.mkdir(parents=True, exist_ok=True)
    provenance = dataclasses.replace(provenance, git_commit=git_commit(), created=utc_now())
    write_run_config(out_dir, run_cfg)
    write_provenance(out_dir, provenance)
    return provenance


def finish_run(out_dir: Path, provenance: Provenance) -> None:
    """Rewrite the provenance (sample counts known only once the data was read)."""
    write_provenance(out_dir, provenance)
