"""Fly a trained controller over rows of an orchard and measure it (``orchardnav eval fly``)."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from orchardnav.eval.metrics import command_histogram, pooled_metrics
from orchardnav.eval.rollout import FlightSpec, RolloutConfig, run_flights
from orchardnav.pilot.shared_control import PilotConfig
from orchardnav.sim.flight import SimConfig


def evaluate(
    controller: str | Path,
    out: str | Path,
    preset: str = "mixed",
    rows: Sequence[int] = (6, 7),
    flights_per_row: int = 1,
    watch: bool = True,
    season: str | None = None,
    time_of_day: str = "noon",
    weather: str = "sunny",
    row_length: float | None = None,
    speed: float = 0.6,
    image_size: int = 128,
    orchard_seed: int = 0,
    seed: int = 0,
    pilot: PilotConfig | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Fly ``controller`` ``flights_per_row`` times along each row; writes ``out/metrics.json``
    (per flight and pooled: intervention rate, interventions per 100 m, distance before each
    failure), ``out/flights/`` and ``out/maps/``. Returns the metrics document."""
    import numpy as np

    from orchardnav.eval.plots import flight_map
    from orchardnav.train.dagger import LOOP_PILOT

    out = Path(out)
    specs = [
        FlightSpec(key=f"r{row}-{j}", mode="shared" if watch else "alone", controller=str(controller),
                   preset=preset, row=row, season=season, time_of_day=time_of_day, weather=weather,
                   orchard_seed=orchard_seed, row_length=row_length, speed=speed,
                   seed=seed * 1_000_003 + 101 * row + j, tags=("eval",))
        for row in rows for j in range(flights_per_row)
    ]
    cfg = RolloutConfig(sim=SimConfig(image_width=image_size, image_height=image_size, speed=speed),
                        pilot=pilot or LOOP_PILOT, record=False)
    results = run_flights(specs, cfg, out, workers=workers, progress=progress, desc="eval flights")
    (out / "maps").mkdir(parents=True, exist_ok=True)
    for r in results:
        flight_map(r, out / "maps" / f"{r.spec.key}.png")
    doc = {
        "controller": str(Path(controller).resolve()),
        "watched": watch,
        "flights": [{"key": r.spec.key, "row": r.spec.row, **r.metrics} for r in results],
        "rollouts": pooled_metrics([r.metrics for r in results]),
        "commands": command_histogram(np.concatenate([r.commands for r in results]),
                                      np.concatenate([r.pilot for r in results])),
        "iteration": "eval",
    }
    tmp = out / ".metrics.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, out / "metrics.json")
    return doc
