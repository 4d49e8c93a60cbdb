"""orchardnav.models: torch modules, the `Controller` protocol and the table of model names.

Names are imported lazily, so ``orchardnav.controller`` stays torch-free for callers that
only need the protocol. The model names, their config classes and controller loaders are one
table, `orchardnav.models.registry.MODELS`.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "Controller": "orchardnav.controller",
    "ConstantController": "orchardnav.controller",
    "VAE": "orchardnav.models.vae",
    "VAEConfig": "orchardnav.models.vae",
    "LatentPolicy": "orchardnav.models.policy",
    "PolicyConfig": "orchardnav.models.policy",
    "StateNormalizer": "orchardnav.models.policy",
    "VAEController": "orchardnav.models.vae_controller",
    "VAEControllerConfig": "orchardnav.models.vae_controller",
    "MODELS": "orchardnav.models.registry",
    "CONTROLLERS": "orchardnav.models.registry",
    "BASELINES": "orchardnav.models.registry",
    "ModelEntry": "orchardnav.models.registry",
    "ModelSpec": "orchardnav.models.registry",
    "available_models": "orchardnav.models.registry",
    "build_model": "orchardnav.models.registry",
    "controller_entry": "orchardnav.models.registry",
    "controller_help": "orchardnav.models.registry",
    "get_model": "orchardnav.models.registry",
    "load_controller": "orchardnav.models.registry",
    "load_model": "orchardnav.models.registry",
    "make_model": "orchardnav.models.registry",
    "model_entry": "orchardnav.models.registry",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'orchardnav.models' has no attribute {name!r}")
