"""Roll-out throughput: short simulated-pilot flights flown by `eval.rollout.run_flights` on a
backend (local processes or Ray actors), recorded as the imitation loop records them."""

from __future__ import annotations

import dataclasses
import os
import platform
import tempfile
import time
from pathlib import Path

from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Backend, as_backend
from orchardnav.eval.rollout import FlightSpec, RolloutConfig, check_workers, run_flights
from orchardnav.imitation.profile import tiny_profile

ROWS = (0, 1, 2, 3, 4, 5)
"""The mixed orchard's training rows; flight i flies row ``ROWS[i % 6]``."""


def bench_specs(flights: int, seed: int = 0) -> list[FlightSpec]:
    """``flights`` demonstrations by the simulated pilot on the tiny profile's short row (6 m),
    each with its own seed and row."""
    conditions = tiny_profile().conditions
    return [FlightSpec(key=f"bench-{i}", mode="demonstrate", controller_name="expert",
                       conditions=conditions.replace(row=ROWS[i % len(ROWS)]),
                       seed=seed * 1_000_003 + i, tags=("bench",))
            for i in range(flights)]


def bench_rollout(workers: int | None = None, backend: str = "local", flights: int = 8,
                  address: str | None = None, record: bool = True, image_size: int = 32,
                  seed: int = 0) -> dict:
    """Fly ``flights`` short flights (the tiny profile's: 6 m rows) and time them.

    The timer runs from the call of `run_flights` to its return: the workers' start (spawned
    processes or Ray actors: imports, env build), the flights and writing their files here. A
    Ray instance is started (or joined, with ``address``) before the timer: a run pays that once.

    Args:
        workers: flights flown at once (default: this machine's cores, or the Ray cluster's
            CPUs with ``address``); 1 on ``local`` flies in this process.
        backend: ``local`` or ``ray``.
        flights: how many flights, ≥ 1.
        address: the Ray cluster to join (``ray`` only); None starts a local Ray instance.
        record: record every tick into the flights' shard datasets (as the loop does).
        image_size: camera side, px (the tiny profile's 32; the quick profile flies 96).
        seed: seeds the flights.

    Returns:
        ``ticks_per_s`` (control ticks, 30 Hz of simulated flight each), ``flights_per_s``,
        ``wall_s``, ``startup_s`` (joining Ray), ``ticks``, ``flights``, ``workers``, ``backend``,
        the camera size and the machine.
    """
    if flights < 1:
        raise OrchardNavError(f"--flights must be ≥ 1, got {flights}")
    chosen = as_backend(Backend(backend, workers, address))
    start = time.perf_counter()
    if chosen.kind == "ray":
        from orchardnav.eval.ray_pool import cluster_cpus, connect  # Ray is an optional extra

        connect(chosen)
        chosen = Backend("ray", workers or cluster_cpus(), address)
    else:
        chosen = Backend("local", check_workers(workers))
    startup = time.perf_counter() - start
    profile = tiny_profile()
    try:
        sim = dataclasses.replace(profile.sim, image_width=image_size, image_height=image_size)
    except ValueError as exc:
        raise OrchardNavError(f"--image-size {image_size}: {exc}") from None
    cfg = RolloutConfig(sim=sim, pilot=profile.pilot, record=record)
    specs = bench_specs(flights, seed)
    with tempfile.TemporaryDirectory(prefix="orchardnav-bench-") as out:
        start = time.perf_counter()
        results = run_flights(specs, cfg, Path(out), workers=chosen, progress=False)
        wall = time.perf_counter() - start
    ticks = sum(len(r.pilot) for r in results)
    return {
        "ticks_per_s": round(ticks / wall, 1),
        "flights_per_s": round(flights / wall, 3),
        "wall_s": round(wall, 2),
        "startup_s": round(startup, 2),
        "ticks": ticks,
        "flights": flights,
        "workers": chosen.workers,
        "backend": chosen.kind,
        "address": chosen.address,
        "record": record,
        "image_hw": [cfg.sim.image_height, cfg.sim.image_width],
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
    }
