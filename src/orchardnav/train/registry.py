"""Baseline name → its training config class and train function, and one call that fits any.

The names are the model registry's `BASELINES` (``orchardnav.models.registry``); this table
adds only what training needs. ``train_baseline(name, data, out)`` writes a run folder that
``orchardnav.models.registry.load_controller(out)`` flies, whatever the baseline::

    from orchardnav.train import default_config, train_baseline
    run = train_baseline("dronet", "runs/ds", "runs/dronet", default_config("dronet"))
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchardnav.errors import OrchardNavError
from orchardnav.models.registry import BASELINES
from orchardnav.train.distributed import refuse_torchrun
from orchardnav.train.dronet import DroNetTrainConfig, PretrainedDroNetTrainConfig, train_dronet
from orchardnav.train.ross2013 import Ross2013TrainConfig, train_ross2013


@dataclass(frozen=True)
class BaselineTraining:
    """How one baseline is trained."""

    config_cls: type
    """Its training config, a frozen dataclass (the CLI's flags are generated from it)."""
    train: Callable[..., Path]
    """``train(data, out_dir, cfg, max_iteration, episodes, resume, cache_dir) -> out_dir``."""
    data_parallel: bool = False
    """Whether it trains data-parallel under torchrun (else it refuses to start there)."""


TRAINING: dict[str, BaselineTraining] = {
    "ross2013": BaselineTraining(Ross2013TrainConfig, train_ross2013),
    "dronet": BaselineTraining(DroNetTrainConfig, train_dronet, data_parallel=True),
    "dronet-pretrained": BaselineTraining(PretrainedDroNetTrainConfig, train_dronet, data_parallel=True),
}
"""One entry per name in `BASELINES` (a test checks that the two name sets are equal)."""


def _training(name: str) -> BaselineTraining:
    if name not in TRAINING:
        raise OrchardNavError(f"unknown baseline {name!r}; expected one of {list(BASELINES)}")
    return TRAINING[name]


def config_type(name: str) -> type:
    """The training-config class of baseline ``name``."""
    return _training(name).config_cls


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
    """Fit baseline ``name`` (one of `BASELINES`) on ``data`` into ``out_dir``; returns it.

    Args:
        name: the baseline, e.g. ``"dronet"``.
        data: a flight dataset path or `FlightDataset` (None only to convert
            ``dronet-pretrained`` without fine-tuning).
        out_dir: the run folder to write (or to resume).
        cfg: its training config, of exactly `config_type(name)` (None: the defaults).
        max_iteration: use demonstrations of imitation iterations ≤ this (default all).
        episodes: episode ids to use (default all); split by episode into train/val.
        resume: continue a killed run in ``out_dir`` (``ross2013`` has nothing to resume).
        cache_dir: where the resized-frame cache lives (default inside the dataset).

    Under torchrun only the ``data_parallel`` baselines start (the DroNets' fits).
    """
    training = _training(name)
    if not training.data_parallel:
        refuse_torchrun(f"baseline {name!r}")
    cfg = cfg if cfg is not None else default_config(name)
    if type(cfg) is not training.config_cls:
        raise OrchardNavError(
            f"baseline {name!r} takes a {training.config_cls.__name__}, got {type(cfg).__name__}"
        )
    return training.train(data, out_dir, cfg, max_iteration, episodes, resume, cache_dir)
