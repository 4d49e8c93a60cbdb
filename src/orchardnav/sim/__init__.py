"""MuJoCo quadrotor in a procedural orchard: dynamics, cascaded control, camera, Gymnasium env.

Importing this package first chooses MuJoCo's OpenGL backend (`orchardnav.sim.gl`): every module
that imports `mujoco` is a sub-module of this one, so none can import it before the choice. The
simulator's names are imported on first use, so ``ENV_ID`` and ``orchardnav.sim.gl`` cost no MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from orchardnav import ENV_ID
from orchardnav.sim import gl

gl.configure()  # before any sub-module imports mujoco; `gl.selected()` says what and why

if TYPE_CHECKING:
    from orchardnav.sim.config import SimConfig
    from orchardnav.sim.disturbances import DisturbanceConfig
    from orchardnav.sim.flight import OrchardSim

_LAZY = {
    "DisturbanceConfig": "orchardnav.sim.disturbances",
    "OrchardSim": "orchardnav.sim.flight",
    "SimConfig": "orchardnav.sim.config",
}

__all__ = ["ENV_ID", "DisturbanceConfig", "OrchardSim", "SimConfig"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
