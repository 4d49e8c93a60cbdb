"""Where a batch of flights is flown: a process pool on this machine, or an actor pool on Ray.

`Backend` names the choice; every function that takes ``workers`` takes a `Backend` too, and a
plain count (or None) there means the local pool, as it always has. Ray is an optional extra
(``pip install 'orchardnav[scale]'``); this module never imports it, `require_ray` checks it is
there when a Ray backend is asked for.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from types import ModuleType
from typing import TypeAlias

from orchardnav.errors import OrchardNavError

BACKENDS = ("local", "ray")
"""``local``: spawned processes on this machine; ``ray``: actors on a Ray cluster (or a local Ray
instance), the flights' files sent back to this process."""
RAY_EXTRA = "pip install 'orchardnav[scale]'"
"""What installs Ray with the version this package needs."""


@dataclass(frozen=True)
class Backend:
    """How a batch's flights are flown in parallel."""

    kind: str = "local"
    """One of `BACKENDS`."""
    workers: int | None = None
    """Flights flown at once (processes or actors); None: one per core of this machine, or on
    a Ray cluster (``address`` given) one per CPU of the cluster."""
    address: str | None = None
    """Ray cluster to join (``ray://head:10001``, ``auto``, ``head:6379``); None: start a local
    Ray instance with ``workers`` CPUs. Ray only."""

    def __post_init__(self) -> None:
        if self.kind not in BACKENDS:
            raise OrchardNavError(f"backend must be one of {', '.join(BACKENDS)}; got {self.kind!r}")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)):
            raise OrchardNavError(f"workers must be an integer ≥ 1 or None, got {self.workers!r}")
        if self.workers is not None and self.workers < 1:
            raise OrchardNavError(f"workers must be ≥ 1, got {self.workers}")
        if self.address is not None and self.kind != "ray":
            raise OrchardNavError(f"--address {self.address!r} names a Ray cluster: it needs --backend ray")
        if self.address is not None and not self.address.strip():
            raise OrchardNavError("--address must name a Ray cluster (ray://HOST:10001, auto), got ''")


Workers: TypeAlias = int | Backend | None
"""What a ``workers`` parameter takes: a count of local processes (None: one per core), or a `Backend`."""


def default_workers() -> int:
    """One worker per core of this machine (a renderer takes one core)."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def as_backend(workers: Workers) -> Backend:
    """``workers`` as a `Backend` (a count or None: the local pool), checked: a bad count is an
    `OrchardNavError`, and so is a Ray backend where Ray is not installed."""
    backend = workers if isinstance(workers, Backend) else Backend(workers=workers)
    if backend.kind == "ray":
        require_ray()
    return backend


def require_ray() -> ModuleType:
    """The ``ray`` module, or an `OrchardNavError` saying how to install it."""
    try:
        return importlib.import_module("ray")
    except ImportError:
        raise OrchardNavError(f"--backend ray needs Ray, which is not installed: {RAY_EXTRA}") from None
