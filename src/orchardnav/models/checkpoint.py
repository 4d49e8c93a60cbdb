"""Checkpoints: a run folder of safetensors weights, a YAML config and a YAML provenance.

A run folder (``orchardnav train …`` writes one)::

    RUN/
      config.yaml         model name, model config, training config (and what else the run needs)
      model.safetensors   the best weights (lowest validation loss); buffers included, e.g. the
                          policy's state-normalisation mean and std
      provenance.yaml     dataset, episodes used, git commit, versions, time
      resume.pt           the latest training state (weights, optimiser, counters, RNGs),
                          what --resume continues from

Every safetensors file carries the model name in its metadata, so weights of one architecture
are never loaded into another, and a truncated or foreign file fails with an `OrchardNavError`.

This module knows the file formats only, never which class a model name is: building a run's
model from its folder is `orchardnav.models.registry.load_model`.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import platform
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import yaml
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file
from torch import nn

from orchardnav.config import from_dict, to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.paths import resolved_path, stored_path

FORMAT_VERSION = 1
"""Version of the run-folder layout; bump when it changes incompatibly."""
CONFIG_FILE = "config.yaml"
WEIGHTS_FILE = "model.safetensors"
PROVENANCE_FILE = "provenance.yaml"
RESUME_FILE = "resume.pt"


@dataclass(frozen=True)
class RunConfig:
    """What ``config.yaml`` holds."""

    model: str
    """Registry name of the model in ``model.safetensors``."""
    model_config: dict[str, Any]
    """The model's config, as plain data (build it with ``config_cls``)."""
    train: dict[str, Any] = field(default_factory=dict)
    """The training config, as plain data."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Anything else the run needs to be rebuilt (e.g. the policy's encoder config)."""
    format: int = FORMAT_VERSION
    """Run-folder layout version."""


@dataclass(frozen=True)
class Provenance:
    """Where a run's weights came from."""

    dataset: str = ""
    """The dataset trained on (stored relative to the run folder; read back absolute)."""
    train_episodes: tuple[int, ...] = ()
    """Episode ids the weights were fitted on."""
    val_episodes: tuple[int, ...] = ()
    """Episode ids held out for validation and early stopping."""
    n_train: int = 0
    """Training samples (images or demonstrations)."""
    n_val: int = 0
    """Validation samples."""
    parent: str = ""
    """The run (or weights file) this one builds on, e.g. the VAE run of a policy, or empty
    (stored relative to the run folder; read back absolute)."""
    max_iteration: int | None = None
    """Highest imitation iteration whose demonstrations were used, None for all."""
    git_commit: str = ""
    """``git describe``-style commit of the code that trained it ("+dirty" if modified)."""
    torch_version: str = str(torch.__version__)
    """torch that trained it."""
    python_version: str = platform.python_version()
    """Python that trained it."""
    created: str = ""
    """ISO-8601 UTC time the run started."""


def git_commit() -> str:
    """The commit of the checked-out source, with ``+dirty`` if modified; empty outside git."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if sha.returncode != 0:
            return ""
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here, capture_output=True, text=True, timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return sha.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def utc_now() -> str:
    """Current UTC time, ISO-8601, seconds."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# --- weights -------------------------------------------------------------------------------


def save_weights(
    module: nn.Module | Mapping[str, torch.Tensor],
    path: str | Path,
    model: str,
    metadata: Mapping[str, str] | None = None,
) -> None:
    """Write a module's state dict (or a tensor dict) as safetensors, atomically."""
    path = Path(path)
    state = module.state_dict() if isinstance(module, nn.Module) else dict(module)
    tensors = {k: v.detach().to("cpu").contiguous().clone() for k, v in state.items()}
    meta = {"model": model, "format": str(FORMAT_VERSION), **(metadata or {})}
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    tmp.replace(path)


def read_weights(path: str | Path, model: str | None = None) -> dict[str, torch.Tensor]:
    """Tensors of a safetensors file; ``model`` given, the file must be that model's."""
    path = Path(path)
    if not path.is_file():
        raise OrchardNavError(f"{path}: weights file not found")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (not a dict)
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise OrchardNavError(f"{path}: not a readable safetensors file ({exc})") from exc
    found = meta.get("model")
    if model is not None and found != model:
        raise OrchardNavError(
            f"{path}: holds weights of model {found!r}, expected a {model!r} checkpoint"
        )
    return tensors


def load_weights(module: nn.Module, path: str | Path, model: str) -> None:
    """Load ``model``'s weights from ``path`` into ``module``; mismatches are named."""
    state = read_weights(path, model)
    load_state(module, state, str(path))


def load_state(module: nn.Module, state: Mapping[str, torch.Tensor], where: str) -> None:
    """``module.load_state_dict(state)`` with missing/unexpected/mis-shaped keys reported."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [
        f"{k}: {tuple(state[k].shape)} vs {tuple(v.shape)}"
        for k, v in own.items()
        if k in state and state[k].shape != v.shape
    ]
    if missing or unexpected or shapes:
        raise OrchardNavError(
            f"{where}: weights do not fit this architecture; missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}, shape mismatches {shapes[:5]}"
        )
    module.load_state_dict(state)


# --- run folders -------------------------------------------------------------------------


def write_run_config(run_dir: str | Path, cfg: RunConfig) -> None:
    """Write ``config.yaml`` atomically."""
    path = Path(run_dir) / CONFIG_FILE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    tmp.replace(path)


def read_run_config(run_dir: str | Path, model: str | None = None) -> RunConfig:
    """``config.yaml`` of a run; ``model`` given, the run must be of that model."""
    run_dir = Path(run_dir)
    path = run_dir / CONFIG_FILE
    if not run_dir.is_dir():
        raise OrchardNavError(f"{run_dir}: run folder not found")
    if not path.is_file():
        raise OrchardNavError(f"{run_dir}: not a training run (no {CONFIG_FILE})")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise OrchardNavError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(data, dict) or "model" not in data:
        raise OrchardNavError(f"{path}: not a run config (no 'model' key)")
    cfg = from_dict(RunConfig, data)
    if cfg.format > FORMAT_VERSION:
        raise OrchardNavError(
            f"{path}: run format {cfg.format} is newer than this orchardnav ({FORMAT_VERSION})"
        )
    if model is not None and cfg.model != model:
        raise OrchardNavError(f"{run_dir}: a {cfg.model!r} run, expected a {model!r} run")
    return cfg


def write_provenance(run_dir: str | Path, prov: Provenance) -> None:
    """Write ``provenance.yaml`` atomically; ``dataset`` and ``parent`` relative to the run folder."""
    prov = dataclasses.replace(
        prov,
        dataset=stored_path(prov.dataset, run_dir) if prov.dataset else "",
        parent=stored_path(prov.parent, run_dir) if prov.parent else "",
    )
    path = Path(run_dir) / PROVENANCE_FILE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(to_dict(prov), sort_keys=False))
    tmp.replace(path)


def read_provenance(run_dir: str | Path) -> Provenance:
    """``provenance.yaml`` of a run."""
    path = Path(run_dir) / PROVENANCE_FILE
    if not path.is_file():
        raise OrchardNavError(f"{run_dir}: no {PROVENANCE_FILE}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise OrchardNavError(f"{path}: not valid YAML ({exc})") from exc
    prov = from_dict(Provenance, data)
    return dataclasses.replace(
        prov,
        dataset=str(resolved_path(prov.dataset, run_dir)) if prov.dataset else "",
        parent=str(resolved_path(prov.parent, run_dir)) if prov.parent else "",
    )


def config_of(cls: type, cfg: RunConfig) -> Any:
    """The run's model config as an instance of ``cls``."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    return from_dict(cls, cfg.model_config)


# --- resume state ----------------------------------------------------------------------


def save_component(module: nn.Module, run_dir: str | Path, model: str, extra: dict[str, Any] | None = None,
                   train: dict[str, Any] | None = None) -> Path:
    """Write a module with a ``cfg`` dataclass as a run folder (``config.yaml`` +
    ``model.safetensors``, each file atomically); ``extra``: what it was fitted from,
    ``train``: its settings."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_weights(module, run_dir / WEIGHTS_FILE, model)
    write_run_config(run_dir, RunConfig(model, to_dict(module.cfg), train or {}, extra or {}))
    return run_dir


def load_component(run_dir: str | Path, model: str, cfg_cls: type, module_cls: type,
                   device: str = "cpu") -> Any:
    """The module of a `save_component` run folder, rebuilt from its config, in eval mode."""
    module = module_cls(config_of(cfg_cls, read_run_config(run_dir, model=model)))
    load_weights(module, Path(run_dir) / WEIGHTS_FILE, model)
    return module.to(device).eval()


def save_resume_state(path: str | Path, state: dict[str, Any]) -> None:
    """Write the trainer's state atomically (a killed write leaves the previous one)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def load_resume_state(path: str | Path) -> dict[str, Any]:
    """Read a trainer state written by `save_resume_state` (tensors and plain data only)."""
    path = Path(path)
    if not path.is_file():
        raise OrchardNavError(f"{path}: nothing to resume (file not found)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged pickle/zip
        why = f"{type(exc).__name__}: {exc}"
        raise OrchardNavError(f"{path}: corrupt resume state ({why})") from exc
    if not isinstance(state, dict) or "epoch" not in state:
        raise OrchardNavError(f"{path}: not a training resume state")
    return state
