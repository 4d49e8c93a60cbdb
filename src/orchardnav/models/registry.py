"""Model registry: a name → its config class, its factory and, optionally, its controller loader.

A model module registers itself at import time::

    registry.register_model("dronet", DroNetConfig, DroNet, load_controller=load_dronet)

Lookups import the project's known model modules first, so ``get_model("dronet")`` works without
the caller importing ``orchardnav.models.dronet``. Checkpoints store the name, so a run can be
rebuilt from its folder (``orchardnav.models.checkpoint``) and a run of another architecture is
refused by name.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchardnav.errors import OrchardNavError

KNOWN_MODULES: tuple[str, ...] = (
    "orchardnav.models.vae",
    "orchardnav.models.policy",
    "orchardnav.models.vae_controller",
    "orchardnav.models.dronet",
    "orchardnav.models.ross2013",
)
"""Modules that register models; imported (when present) before any lookup."""


@dataclass(frozen=True)
class ModelSpec:
    """One registered model."""

    name: str
    """Registry key, also written into checkpoints."""
    config_cls: type
    """Frozen dataclass holding the model's sizes."""
    factory: Callable[[Any], Any]
    """``factory(config) -> model`` (an ``nn.Module`` for torch models)."""
    load_controller: Callable[..., Any] | None = None
    """``load_controller(run_dir, device=...) -> Controller`` for runs whose model flies."""
    description: str = ""
    """One line for listings."""


_REGISTRY: dict[str, ModelSpec] = {}
_imported = False


def register_model(
    name: str,
    config_cls: type,
    factory: Callable[[Any], Any],
    *,
    load_controller: Callable[..., Any] | None = None,
    description: str = "",
) -> ModelSpec:
    """Register ``name``; re-registering the same factory (a module re-import) is allowed."""
    spec = ModelSpec(name, config_cls, factory, load_controller, description)
    old = _REGISTRY.get(name)
    if old is not None and (old.factory.__qualname__, old.factory.__module__) != (
        factory.__qualname__,
        factory.__module__,
    ):
        raise ValueError(f"model name {name!r} is already registered by {old.factory!r}")
    _REGISTRY[name] = spec
    return spec


def _import_known() -> None:
    global _imported
    if _imported:
        return
    _imported = True
    for module in KNOWN_MODULES:
        if importlib.util.find_spec(module) is not None:
            importlib.import_module(module)


def available_models() -> list[str]:
    """Registered model names, sorted."""
    _import_known()
    return sorted(_REGISTRY)


def get_model(name: str) -> ModelSpec:
    """The spec registered as ``name``; an unknown name is an error listing the known ones."""
    _import_known()
    if name not in _REGISTRY:
        raise OrchardNavError(f"unknown model {name!r}; registered: {sorted(_REGISTRY)}")
    return _REGISTRY[name]


def make_model(name: str, config: Any = None) -> Any:
    """Build model ``name`` from ``config`` (its config class's defaults when None)."""
    spec = get_model(name)
    if config is None:
        config = spec.config_cls()
    if not isinstance(config, spec.config_cls):
        raise TypeError(
            f"model {name!r} takes a {spec.config_cls.__name__}, got {type(config).__name__}"
        )
    return spec.factory(config)


def load_controller(run_dir: str | Path, device: str = "cpu") -> Any:
    """The `Controller` a training run's folder describes, whatever model it holds."""
    from orchardnav.models.checkpoint import read_run_config

    name = read_run_config(run_dir).model
    spec = get_model(name)
    if spec.load_controller is None:
        raise OrchardNavError(f"{run_dir}: a {name!r} run does not fly on its own")
    return spec.load_controller(run_dir, device=device)
