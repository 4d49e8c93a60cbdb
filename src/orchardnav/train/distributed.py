"""Data-parallel training under torchrun: who this process is, its process group, its shard.

torchrun (``python -m torch.distributed.run``) starts one process per rank and tells each who it
is through the environment: ``WORLD_SIZE`` (ranks in all, over all nodes), ``RANK`` (this one,
0 … WORLD_SIZE - 1), ``LOCAL_RANK`` (this one on its node: the CUDA device it drives) and
``MASTER_ADDR`` / ``MASTER_PORT`` (where the ranks meet). `env_of` reads them. Without
``WORLD_SIZE``, or with ``WORLD_SIZE=1``, training is one process: no process group, and the
`Trainer` runs exactly as it always has.

`session` opens the process group (gloo on CPU, nccl on CUDA, each rank on ``cuda:LOCAL_RANK``)
and yields a `Distributed`: the collectives the trainer needs, and `Distributed.main_only` /
`Distributed.main_first` for what rank 0 does alone (the run folder, the frame cache) before
the others go on.

Sharding (`shard_indices`): every rank draws the same permutation of the training set, seeded by
(seed, epoch), and takes the strided slice ``perm[rank::world_size]`` of its first
``n - n % world_size`` entries. The shards are disjoint, every rank has ``n // world_size``
samples (so all run the same number of steps), and the ``n % world_size`` samples left out of an
epoch (fewer than one per rank) are other ones each epoch. The first ``k`` samples of all shards
together are the permutation's first ``k · world_size`` entries: a step of ``world_size`` ranks
of ``batch_size`` each sees what one process with ``world_size · batch_size`` would.
"""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import torch
import torch.distributed as dist
from torch import nn

from orchardnav.errors import OrchardNavError

log = logging.getLogger(__name__)

BACKENDS = ("auto", "gloo", "nccl")
"""Process-group backends: ``auto`` is nccl on CUDA, gloo on CPU."""
ENV_VARS = ("WORLD_SIZE", "RANK", "LOCAL_RANK")
"""What torchrun sets for every rank (besides ``MASTER_ADDR`` and ``MASTER_PORT``)."""

T = TypeVar("T")


def epoch_permutation(n: int, seed: int, epoch: int) -> torch.Tensor:
    """The order of epoch ``epoch``'s samples: (n,) int64, a permutation seeded by (seed, epoch)."""
    g = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    return torch.randperm(n, generator=g)


def shard_indices(n: int, seed: int, epoch: int, world_size: int = 1, rank: int = 0) -> torch.Tensor:
    """Rank ``rank``'s samples of epoch ``epoch``, in the order it trains on them.

    Args:
        n: samples in the training set.
        seed: the training seed.
        epoch: the epoch, 0-based.
        world_size: ranks in all (1: one process, the whole permutation).
        rank: this rank, in 0 … world_size - 1.

    Returns:
        (n // world_size,) int64 indices into the training set: ``perm[rank::world_size]`` of the
        epoch's permutation, its last ``n % world_size`` entries left out.
    """
    if world_size < 1 or not 0 <= rank < world_size:
        raise ValueError(f"rank must be in 0..world_size-1 with world_size >= 1, got rank {rank} "
                         f"of world_size {world_size}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    perm = epoch_permutation(n, seed, epoch)
    return perm[rank : n - n % world_size : world_size]


def rank_seed(seed: int, rank: int) -> int:
    """Seed of rank ``rank``'s augmentation and sampling generator (rank 0: ``seed`` itself), so
    the ranks draw different augmentations for their different samples."""
    return seed if rank == 0 else seed + 1_000_000_007 * rank


@dataclass(frozen=True)
class DistEnv:
    """Who this process is among the ranks torchrun started."""

    world_size: int = 1
    """Ranks in all, over all nodes."""
    rank: int = 0
    """This process's rank, in 0 … world_size - 1; rank 0 writes the run's files."""
    local_rank: int = 0
    """Its rank on this node: the index of the CUDA device it trains on."""

    @property
    def distributed(self) -> bool:
        """True when there is more than one rank (a process group is needed)."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """True on rank 0."""
        return self.rank == 0


def _int_var(environ: Mapping[str, str], name: str) -> int:
    text = environ[name]
    try:
        return int(text)
    except ValueError:
        raise OrchardNavError(f"${name} must be an integer (torchrun sets it), got {text!r}") from None


def env_of(environ: Mapping[str, str] | None = None) -> DistEnv:
    """This process's place among torchrun's ranks, from ``environ`` (default ``os.environ``).

    No ``WORLD_SIZE``: one process (``DistEnv()``; a ``RANK`` without it is ignored, with a
    warning). ``WORLD_SIZE`` without ``RANK`` or ``LOCAL_RANK``, a non-integer or an
    out-of-range value is an error naming the variable.
    """
    environ = os.environ if environ is None else environ
    if "WORLD_SIZE" not in environ:
        stray = [v for v in ("RANK", "LOCAL_RANK") if v in environ]
        if stray:
            warnings.warn(f"${stray[0]} is set but $WORLD_SIZE is not: training in one process "
                          f"(torchrun sets {', '.join(ENV_VARS)})", stacklevel=2)
        return DistEnv()
    missing = [v for v in ENV_VARS if v not in environ]
    if missing:
        names = " and ".join("$" + v for v in missing)
        raise OrchardNavError(f"$WORLD_SIZE is set but {names} {'is' if len(missing) == 1 else 'are'} "
                              f"not; start data-parallel training with torchrun, which sets "
                              f"{', '.join(ENV_VARS)}")
    world, rank, local = (_int_var(environ, v) for v in ENV_VARS)
    if world < 1:
        raise OrchardNavError(f"$WORLD_SIZE must be >= 1, got {world}")
    if not 0 <= rank < world:
        raise OrchardNavError(f"$RANK must be in 0..{world - 1} ($WORLD_SIZE={world}), got {rank}")
    if not 0 <= local < world:
        raise OrchardNavError(f"$LOCAL_RANK must be in 0..{world - 1} ($WORLD_SIZE={world}), "
                              f"got {local}")
    return DistEnv(world, rank, local)


def is_main_process() -> bool:
    """True unless this is a rank other than 0 of a torchrun launch (reads the environment)."""
    return env_of().is_main


def refuse_torchrun(what: str) -> None:
    """Raise if this process is one of several torchrun ranks: ``what`` runs in one process."""
    env = env_of()
    if env.distributed:
        raise OrchardNavError(f"{what} runs in one process, not data-parallel; start it without "
                              f"torchrun (this is rank {env.rank} of {env.world_size})")


def rank_device(device: str, local_rank: int) -> torch.device:
    """The device a rank trains on: ``cuda:LOCAL_RANK`` for ``cuda`` (``auto`` with CUDA), else CPU."""
    if device not in ("auto", "cpu", "cuda"):
        raise OrchardNavError(f"device must be one of ('auto', 'cpu', 'cuda'), got {device!r}")
    if device == "cpu" or (device == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise OrchardNavError("device 'cuda' asked for, but torch sees no CUDA device")
    count = torch.cuda.device_count()
    if local_rank >= count:
        raise OrchardNavError(f"rank with $LOCAL_RANK={local_rank} needs CUDA device {local_rank}, but "
                              f"this node has {count}; start at most {count} ranks per node "
                              f"(--nproc-per-node)")
    return torch.device("cuda", local_rank)


def resolve_backend(backend: str, device: torch.device) -> str:
    """``auto`` → nccl on CUDA, gloo on CPU; nccl without CUDA (or without nccl) is an error."""
    if backend not in BACKENDS:
        raise OrchardNavError(f"dist_backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = "nccl" if device.type == "cuda" else "gloo"
    if backend == "nccl":
        if device.type != "cuda":
            raise OrchardNavError("dist_backend 'nccl' needs CUDA devices, but this run trains on the "
                                  "CPU; use --dist-backend gloo (or auto), or --device cuda")
        if not dist.is_nccl_available():
            raise OrchardNavError("dist_backend 'nccl' asked for, but this torch build has no nccl")
    elif not dist.is_gloo_available():
        raise OrchardNavError("dist_backend 'gloo' asked for, but this torch build has no gloo")
    return backend


class Distributed:
    """This process's rank in a training run, and the collectives the trainer uses.

    With one rank (``env.distributed`` False) every method is the single-process no-op: no
    process group is touched.

    Args:
        env: who this process is.
        device: the device this rank trains on.
        backend: the process group's backend (``""`` with one rank).
    """

    def __init__(self, env: DistEnv, device: torch.device, backend: str = "") -> None:
        self.env, self.device, self.backend = env, device, backend

    @property
    def distributed(self) -> bool:
        """True with more than one rank."""
        return self.env.distributed

    @property
    def world_size(self) -> int:
        """Ranks in all."""
        return self.env.world_size

    @property
    def rank(self) -> int:
        """This rank."""
        return self.env.rank

    @property
    def is_main(self) -> bool:
        """True on rank 0, which writes the run's files."""
        return self.env.is_main

    def barrier(self) -> None:
        """Wait until every rank got here."""
        if self.distributed:
            dist.barrier()

    def broadcast_object(self, obj: Any) -> Any:
        """Rank 0's ``obj`` (any picklable value), on every rank."""
        if not self.distributed:
            return obj
        box = [obj if self.is_main else None]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def all_gather_object(self, obj: Any) -> list[Any]:
        """Every rank's ``obj``, in rank order, on every rank."""
        if not self.distributed:
            return [obj]
        out: list[Any] = [None] * self.world_size
        dist.all_gather_object(out, obj)
        return out

    def gather_object(self, obj: Any) -> list[Any] | None:
        """Every rank's ``obj`` in rank order on rank 0; None on the others."""
        if not self.distributed:
            return [obj]
        out: list[Any] | None = [None] * self.world_size if self.is_main else None
        dist.gather_object(obj, out, dst=0)
        return out

    def sync_buffers(self, module: nn.Module) -> None:
        """Give every rank rank 0's buffers (batch-norm running statistics) of ``module``."""
        if self.distributed:
            for buf in module.buffers():
                dist.broadcast(buf, src=0)

    def main_only(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on rank 0 alone and return its result (picklable) on every rank.

        The other ranks wait; when ``fn`` fails on rank 0 they fail too, with its message,
        instead of waiting forever.
        """
        return self._on_main(fn, share=True)

    def main_first(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on rank 0, then on the others (rank 0 builds a cache the others then
        read); each rank returns its own result. A failure on rank 0 fails the others too."""
        result = self._on_main(fn, share=False)
        return result if self.is_main else fn()

    def _on_main(self, fn: Callable[[], Any], share: bool) -> Any:
        if not self.distributed:
            return fn()
        if self.is_main:
            try:
                result = fn()
            except BaseException as exc:
                self.broadcast_object(("error", f"{type(exc).__name__}: {exc}"))
                raise
            self.broadcast_object(("ok", result if share else None))
            return result
        status, value = self.broadcast_object(None)
        if status == "error":
            raise OrchardNavError(f"rank 0 failed: {value}")
        return value


@contextlib.contextmanager
def session(device: str = "auto", backend: str = "auto",
            environ: Mapping[str, str] | None = None) -> Iterator[Distributed]:
    """The `Distributed` of this process, its process group open while the block runs.

    With one rank nothing is opened. Under torchrun the group is created (``env://``: from
    ``MASTER_ADDR``/``MASTER_PORT``) and destroyed on leaving, unless it was open already (then
    it is used and left open).

    Args:
        device: the trainer's ``device`` (``auto``, ``cpu``, ``cuda``).
        backend: one of `BACKENDS`.
        environ: the environment to read (default ``os.environ``).
    """
    env = env_of(environ)
    if not env.distributed:
        if backend not in BACKENDS:
            raise OrchardNavError(f"dist_backend must be one of {BACKENDS}, got {backend!r}")
        yield Distributed(env, rank_device(device, 0))
        return
    dev = rank_device(device, env.local_rank)
    name = resolve_backend(backend, dev)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    owns = not dist.is_initialized()
    if owns:
        environ = os.environ if environ is None else environ
        missing = [v for v in ("MASTER_ADDR", "MASTER_PORT") if v not in environ]
        if missing:
            names = " and ".join("$" + v for v in missing)
            raise OrchardNavError(f"$WORLD_SIZE is set but {names} {'is' if len(missing) == 1 else 'are'} "
                                  f"not; start data-parallel training with torchrun")
        dist.init_process_group(name, init_method="env://", world_size=env.world_size, rank=env.rank)
    elif (dist.get_world_size(), dist.get_rank()) != (env.world_size, env.rank):
        raise OrchardNavError(
            f"the open process group has rank {dist.get_rank()} of {dist.get_world_size()}, the "
            f"environment says rank {env.rank} of {env.world_size}")
    if env.is_main:
        log.info("data-parallel training on %d ranks (%s, %s)", env.world_size, name, dev.type)
    try:
        yield Distributed(env, dev, name)
    finally:
        if owns and dist.is_initialized():
            dist.destroy_process_group()
