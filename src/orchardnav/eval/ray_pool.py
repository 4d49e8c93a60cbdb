"""A pool of Ray actors that run functions, one call at a time each: `ProcessPoolExecutor`'s
counterpart on a Ray cluster.

An actor is a long-lived worker process (one CPU): whatever a call leaves in its module
globals (a simulator, a loaded controller) is there for its next call, as in a pool process.
Calls and results travel by Ray's object store, so an actor may run on another machine;
nothing here reads or writes a file.

Ray is imported here at the top: import this module only when a Ray backend is asked for
(`orchardnav.eval.backend`), as Ray is an optional extra.
"""

from __future__ import annotations

import logging
import socket
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

import ray
from ray.exceptions import RayActorError, RayTaskError, WorkerCrashedError

from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Backend, default_workers

log = logging.getLogger(__name__)

WORKER_LOST = (RayActorError, WorkerCrashedError)
"""What `ray.get` raises when the worker of a call died (killed, out of memory, its node lost)."""


class WorkerLost(OrchardNavError):
    """A worker process of the pool died during a call."""


REACH_TIMEOUT_S = 10.0
"""How long `connect` tries to open a TCP connection to a cluster's head first, s: Ray itself
waits minutes on an address nobody answers."""


def check_reachable(address: str) -> None:
    """Refuse a ``HOST:PORT`` or ``ray://HOST:PORT`` address whose port does not answer within
    `REACH_TIMEOUT_S` (``auto`` and other forms are left to Ray)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=REACH_TIMEOUT_S).close()
    except OSError as exc:
        raise OrchardNavError(f"--address {address}: no Ray head answers there "
                              f"({exc.strerror or type(exc).__name__})") from None


def connect(backend: Backend) -> None:
    """Join the Ray cluster at ``backend.address``, or start a local Ray instance with
    ``backend.workers`` CPUs (default: this machine's cores); nothing when this process is
    connected already (to whichever instance). A local instance lives until this process exits."""
    if ray.is_initialized():
        return
    if backend.address is not None:
        check_reachable(backend.address)
    try:
        if backend.address is None:
            ray.init(num_cpus=backend.workers or default_workers(), include_dashboard=False,
                     logging_level=logging.WARNING)
        else:
            ray.init(address=backend.address, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {backend.address}" if backend.address else "a local Ray instance"
        raise OrchardNavError(f"--backend ray: cannot start or reach {where} ({exc})") from None


def cluster_cpus() -> int:
    """CPUs of the connected Ray cluster (its nodes now)."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


@ray.remote(num_cpus=1)
class _Worker:
    """One worker: runs ``initializer`` once, then each call it is given."""

    def __init__(self, initializer: Callable[[], None] | None) -> None:
        if initializer is not None:
            initializer()

    def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        return fn(*args)


class RayPool:
    """``size`` actors on the Ray cluster of ``backend`` (connected or started by `connect`),
    at most one per CPU of the cluster.

    `submit` queues calls; `results` hands each call's result back as it is done (in any order),
    starting queued calls on the actors that come free. Use it as a context manager: the actors
    end with it. A call that raises re-raises its exception in `results`; a call whose worker
    died raises `WorkerLost`.
    """

    def __init__(self, backend: Backend, size: int, initializer: Callable[[], None] | None = None) -> None:
        connect(backend)
        cpus = cluster_cpus()
        if size > cpus:
            log.warning("workers %d > the Ray cluster's %d CPUs: flying on %d", size, cpus, cpus)
        self.size = min(size, cpus)
        self._actors = [_Worker.remote(initializer) for _ in range(self.size)]
        self._idle = deque(self._actors)
        self._queue: deque[tuple[Callable[..., Any], tuple[Any, ...]]] = deque()
        self._running: dict[Any, Any] = {}  # ObjectRef of a call → its actor

    def put(self, value: Any) -> Any:
        """``value`` in the object store, once: pass the reference as an argument of `submit` (at
        the top level) and each call gets the value without sending it again."""
        return ray.put(value)

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """Queue the call ``fn(*args)`` (``fn`` importable by name on the workers)."""
        self._queue.append((fn, args))

    def _start(self) -> None:
        while self._queue and self._idle:
            fn, args = self._queue.popleft()
            actor = self._idle.popleft()
            self._running[actor.call.remote(fn, *args)] = actor

    def _take(self, ref: Any) -> Any:
        actor = self._running.pop(ref)
        try:
            result = ray.get(ref)
        except WORKER_LOST as exc:  # the actor is gone: it takes no more calls
            raise WorkerLost(f"a Ray worker process died ({type(exc).__name__})") from None
        except RayTaskError as exc:  # the call raised: its own exception, the worker's traceback chained
            self._idle.append(actor)
            raise exc.cause from exc
        self._idle.append(actor)
        return result

    def results(self) -> Iterator[Any]:
        """Each queued call's result, as it is done."""
        self._start()
        while self._running:
            (ref,), _ = ray.wait(list(self._running), num_returns=1)
            result = self._take(ref)
            self._start()
            yield result
        if self._queue:
            raise WorkerLost(f"no worker left for {len(self._queue)} queued calls")

    def landing(self) -> Iterator[Any]:
        """Drop the queued calls and hand back those under way as they end; a call that fails
        here is logged and skipped (a result being handed back is the caller's concern)."""
        self._queue.clear()
        while self._running:
            (ref,), _ = ray.wait(list(self._running), num_returns=1)
            try:
                result = self._take(ref)
            except Exception as exc:  # already failing: the others still land
                log.warning("a call under way failed as the pool was stopped: %s", exc)
                continue
            yield result

    def close(self) -> None:
        """End the actors (their calls under way too)."""
        for actor in self._actors:
            ray.kill(actor)
        self._actors.clear()
        self._idle.clear()
        self._running.clear()

    def __enter__(self) -> RayPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
