"""Fly a trained controller over rows of an orchard and measure it (``orchardnav eval fly``)."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.config import to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers, as_backend
from orchardnav.eval.metrics import command_histogram, pooled_metrics
from orchardnav.eval.plots import flight_map
from orchardnav.eval.rollout import FlightSpec, RolloutConfig, run_flights
from orchardnav.lock import FolderLock
from orchardnav.models.builtin import builtin_controller, is_builtin
from orchardnav.models.checkpoint import read_run_config
from orchardnav.models.onnx_runtime import is_onnx_file
from orchardnav.paths import make_folder
from orchardnav.world.conditions import FlightConditions
from orchardnav.world.presets import PRESETS

EVAL_ROWS = (6, 7)
"""Rows of the mixed orchard the imitation loop never flies (its training rows are 0–5)."""


def evaluate(
    controller: str | Path,
    out: str | Path,
    conditions: FlightConditions | None = None,
    rows: Sequence[int] = EVAL_ROWS,
    flights_per_row: int = 1,
    watch: bool = True,
    seed: int = 0,
    rollout: RolloutConfig | None = None,
    workers: Workers = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Fly ``controller`` ``flights_per_row`` times along each of ``rows``.

    Args:
        controller: run folder of a trained controller (``models.registry.load_controller``).
        out: folder for ``metrics.json`` (per flight and pooled: intervention rate,
            interventions per 100 m, distance before each failure), ``flights/`` and ``maps/``.
        conditions: the flights' conditions (preset, season, light, speed, …); ``row`` is
            replaced by each of ``rows``. Default: `FlightConditions()`.
        rows: flight rows (lanes).
        flights_per_row: flights per row, each with its own seed.
        watch: the simulated pilot watches and takes over (else the agent flies alone).
        seed: seeds the flights.
        rollout: camera, drone and pilot (default: 128×128 camera, the default pilot).
        workers: processes (default: one per core), or a `Backend` (flights on Ray).
        progress: a progress bar on a terminal.

    Returns:
        The metrics document (also ``out/metrics.json``).
    """
    base = conditions or FlightConditions()
    if not rows or flights_per_row < 1:
        raise OrchardNavError(f"eval: need one or more rows and flights ≥ 1, got rows={list(rows)}, "
                              f"flights={flights_per_row}")
    try:
        flights = [(base.replace(row=int(row)), j) for row in rows for j in range(flights_per_row)]
    except (ValueError, OrchardNavError) as exc:
        raise OrchardNavError(f"eval: {exc}") from exc
    out = Path(out)
    check_rows(base, rows)
    check_flown(controller)
    backend = as_backend(workers)
    if backend.workers is not None and backend.workers > len(flights):
        raise OrchardNavError(f"--workers {backend.workers}: at most {len(flights)}, one per flight "
                              f"({len(rows)} rows × {flights_per_row} flights a row)")
    make_folder(out, "folder", "--out")
    with FolderLock(out, "evaluation output"):  # one writer: a second is refused, changing nothing
        return _fly_and_measure(controller, out, base, flights, watch, seed, rollout, workers, progress)


def check_rows(conditions: FlightConditions, rows: Sequence[int], flag: str = "--rows") -> None:
    """Refuse, before anything is made, a row the orchard of ``conditions`` does not have."""
    lanes = PRESETS[conditions.preset].n_tree_rows - 1
    bad = [int(r) for r in rows if not 0 <= int(r) < lanes]
    if bad:
        raise OrchardNavError(f"{flag} {','.join(map(str, bad))}: the {conditions.preset} orchard has "
                              f"rows 0 to {lanes - 1}")


def check_flown(controller: str | Path) -> None:
    """Refuse, before anything is made, a controller that is neither a run folder, an ONNX file
    nor a built-in one (`orchardnav.models.builtin`)."""
    if is_builtin(controller):
        builtin_controller(str(controller))
        return
    if is_onnx_file(controller):
        if not Path(controller).is_file():
            raise OrchardNavError(f"--controller {controller}: no such .onnx file")
        return
    read_run_config(controller)


def _fly_and_measure(
    controller: str | Path,
    out: Path,
    base: FlightConditions,
    flights: list[tuple[FlightConditions, int]],
    watch: bool,
    seed: int,
    rollout: RolloutConfig | None,
    workers: Workers,
    progress: bool,
) -> dict[str, Any]:
    """`evaluate` once ``out`` is locked: fly ``flights`` (conditions, index in row), draw, measure."""
    specs = [
        FlightSpec(key=f"r{c.row}-{j}", mode="shared" if watch else "alone", controller=str(controller),
                   conditions=c, seed=seed * 1_000_003 + 101 * c.row + j, tags=("eval",))
        for c, j in flights
    ]
    cfg = rollout or RolloutConfig(record=False)
    results = run_flights(specs, cfg, out, workers=workers, progress=progress, desc="eval flights")
    (out / "maps").mkdir(parents=True, exist_ok=True)
    for r in results:
        flight_map(r, out / "maps" / f"{r.spec.key}.png")
    doc = {
        "controller": str(controller) if is_builtin(controller) else str(Path(controller).resolve()),
        "watched": watch,
        "conditions": to_dict(base),
        "flights": [{"key": r.spec.key, "row": r.spec.conditions.row, **r.metrics} for r in results],
        "rollouts": pooled_metrics([r.metrics for r in results]),
        "commands": command_histogram(np.concatenate([r.commands for r in results]),
                                      np.concatenate([r.pilot for r in results])),
        "iteration": "eval",
    }
    tmp = out / ".metrics.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, out / "metrics.json")
    return doc
