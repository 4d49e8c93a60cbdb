"""Shared set-up of a training run: the dataset, the episode split, the run folder, resume."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

from orchardnav.config import from_dict, to_dict
from orchardnav.errors import OrchardNavError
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


def open_dataset(data: Any) -> Any:
    """A `FlightDataset` from a path, or ``data`` itself if it already is one."""
    from orchardnav.data.reader import FlightDataset

    if isinstance(data, FlightDataset):
        return data
    return FlightDataset(Path(data))


def split(ds: Any, val_fraction: float, seed: int, episodes: Any = None) -> tuple[list, list]:
    """Train/validation episode ids (by episode, never by tick: neighbours are near copies)."""
    from orchardnav.data.torch import split_episodes

    return split_episodes(ds, val_fraction=val_fraction, seed=seed, episodes=episodes)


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
