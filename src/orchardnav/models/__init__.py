"""orchardnav.models: torch modules and the `Controller` protocol.

Names are imported lazily, so ``orchardnav.controller`` stays torch-free for callers that
only need the protocol.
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
    "register_model": "orchardnav.models.registry",
    "get_model": "orchardnav.models.registry",
    "make_model": "orchardnav.models.registry",
    "available_models": "orchardnav.models.registry",
    "load_controller": "orchardnav.models.registry",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'orchardnav.models' has no attribute {name!r}")
