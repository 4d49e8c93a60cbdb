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
from orchardnav.eval.runtime import GRAPHS_DIR, flown_as
from orchardnav.imitation.profile import tiny_profile

ROWS = (0, 1, 2, 3, 4, 5)
"""The mixed orchard's training rows; flight i flies row ``ROWS[i % 6]``."""


def bench_specs(flights: int, seed: int = 0, controller: str | None = None) -> list[FlightSpec]:
    """``flights`` flights on the tiny profile's short row (6 m), each with its own seed and row:
    demonstrations by the simulated pilot, or ``controller`` flying under its watch."""
    conditions = tiny_profile().conditions
    mode, name = ("shared", "bench") if controller else ("demonstrate", "expert")
    return [FlightSpec(key=f"bench-{i}", mode=mode, controller=controller, controller_name=name,
                       conditions=conditions.replace(row=ROWS[i % len(ROWS)]),
                       seed=seed * 1_000_003 + i, tags=("bench",))
            for i in range(flights)]


def bench_rollout(workers: int | None = None, backend: str = "local", flights: int = 8,
                  address: str | None = None, record: bool = True, image_size: int = 32,
                  seed: int = 0, controller: str | Path | None = None, runtime: str = "auto") -> dict:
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
        controller: a trained controller's run folder (or ``.onnx`` file) flies, the pilot
            watching as in the loop's roll-outs; None: the pilot flies alone.
        runtime: what the controller runs on (`orchardnav.eval.runtime.RUNTIMES`); its graph
            is exported before the timer starts (``export_s``).

    Returns:
        ``ticks_per_s`` (control ticks, 30 Hz of simulated flight each), ``flights_per_s``,
        ``wall_s``, ``startup_s`` (joining Ray), ``ticks``, ``flights``, ``workers``, ``backend``,
        ``export_s``, ``runtime`` (what the controller ran on), the camera size and the machine.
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
    cfg = RolloutConfig(sim=sim, pilot=profile.pilot, record=record, runtime=runtime)
    run = None
    if controller is not None:
        run = str(Path(controller).resolve())
        if not Path(run).exists():
            raise OrchardNavError(f"{controller}: no such controller run folder or .onnx file")
    specs = bench_specs(flights, seed, run)
    with tempfile.TemporaryDirectory(prefix="orchardnav-bench-") as out:
        start = time.perf_counter()
        # the export, untimed: into the flights' folder, where run_flights finds it made
        flown_as([run] if run else [], runtime, (image_size, image_size), Path(out) / GRAPHS_DIR)
        export = time.perf_counter() - start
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
        "controller": run,
        "runtime": results[0].metrics.get("runtime", "none") if run else "none",
        "export_s": round(export, 2),
        "image_hw": [cfg.sim.image_height, cfg.sim.image_width],
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
    }
