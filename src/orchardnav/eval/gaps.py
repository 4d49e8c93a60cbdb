"""Controllers flown in rows with missing trees, on the same flights, and their failures set
against the gaps (``orchardnav eval gaps``).

Each controller flies every flight twice: alone (how far it gets before a collision or a
timeout, m) and under the simulated pilot's watch (its take-overs). A failure is *at a gap*
when a missing tree of either tree line bounding the lane lies within
`eval.failures.NEAR_MISSING_TREE_M` of it along the row (`eval.failures.failure_causes`).
The flights' seeds depend on the row and the index only, so every controller meets the same
orchard, gusts and pilot.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers
from orchardnav.eval.failures import (
    NEAR_MISSING_TREE_M,
    failure_causes,
    failure_summary,
    flight_orchard,
    missing_tree_slots,
)
from orchardnav.eval.metrics import alone_metrics, paired_ttest, sample_summary
from orchardnav.eval.rollout import FlightResult, FlightSpec, RolloutConfig, run_flights
from orchardnav.world.conditions import FlightConditions

GAP_MISSING_RATE = 0.25
"""Default probability that a tree is missing in the gap flights (the presets: 0.03–0.04)."""
REPORT_FILE = "gaps.json"
"""``OUT/gaps.json``: the comparison."""
MODES = {"alone": "alone", "watched": "shared"}
"""Each arm's two flights of a row: alone, and under the pilot's watch (`FlightSpec.mode`)."""


def gap_specs(run: str | Path, name: str, mode: str, conditions: FlightConditions, rows: Sequence[int],
              flights_per_row: int, seed: int) -> list[FlightSpec]:
    """The flights of controller ``run`` in ``mode`` (``alone`` or ``shared``): ``flights_per_row``
    along each of ``rows``, seeded by (seed, row, index) alone."""
    return [FlightSpec(key=f"r{row}-{j}", mode=mode, controller=str(run), controller_name=name,
                       conditions=conditions.replace(row=int(row)),
                       seed=seed * 1_000_003 + 101 * int(row) + j, tags=("gaps",))
            for row in rows for j in range(flights_per_row)]


def gap_exposure(result: FlightResult, near_m: float = NEAR_MISSING_TREE_M) -> float:
    """The share of a flight's ticks within ``near_m`` of a missing tree along x: where its
    failures would fall at a gap by chance."""
    slots = missing_tree_slots(flight_orchard(result.spec.conditions), result.spec.conditions.row)
    if not len(slots) or not len(result.xy_world):
        return 0.0
    x = result.xy_world[:, 0]
    return float(np.mean(np.min(np.abs(x[:, None] - slots[None, :]), axis=1) <= near_m))


def gap_arm(alone: Sequence[FlightResult], watched: Sequence[FlightResult]) -> dict[str, Any]:
    """One controller's gap flights: ``alone`` (`alone_metrics`, the distances' `sample_summary`,
    collisions at a gap) and ``watched`` (`failure_summary`'s counts, failures at a gap per
    100 m, their share of all failures and, against it, the share of the ticks at a gap; each
    flight's failures and failures at a gap, in flight order)."""
    solo = alone_metrics([r.metrics for r in alone])
    causes = [failure_causes(r) for r in watched]
    at_gap = sum(c["near_missing_tree"] for r in alone for c in failure_causes(r) if c["collision"])
    seen = failure_summary(watched)
    distance = float(seen["distance_m"])
    gaps = int(seen["near_missing_tree"])
    return {
        "alone": {"distance_m": sample_summary(solo["distances_m"]), "completed": solo["completed"],
                  "collisions": solo["collisions"], "timeouts": solo["timeouts"],
                  "collisions_at_gap": int(at_gap), "flights": solo["flights"]},
        "watched": {"flights": seen["flights"], "failures": seen["failures"], "failures_at_gap": gaps,
                    "distance_m": distance, "failures_per_100m": seen["failures_per_100m"],
                    "gap_failures_per_100m": 100.0 * gaps / distance if distance > 0 else None,
                    "gap_failure_share": gaps / seen["failures"] if seen["failures"] else None,
                    "gap_tick_share": float(np.mean([gap_exposure(r) for r in watched])) if watched else None,
                    "collisions": seen["collisions"],
                    "failures_by_flight": [len(c) for c in causes],
                    "gap_failures_by_flight": [sum(bool(f["near_missing_tree"]) for f in c) for c in causes]},
    }


def paired_arms(arm: dict[str, Any], reference: dict[str, Any]) -> dict[str, Any]:
    """`gap_arm` ``arm`` less ``reference`` flight by flight, on the same flights: the alone
    distance before a failure (m) and, watched, the failures and the failures at a gap per
    flight, each a `sample_summary` with its `paired_ttest`."""
    def flights(a: dict[str, Any]) -> dict[str, list[float]]:
        return {"alone_distance_m": a["alone"]["distance_m"]["values"],
                "watched_failures": a["watched"]["failures_by_flight"],
                "watched_gap_failures": a["watched"]["gap_failures_by_flight"]}

    ref = flights(reference)
    out = {}
    for key, values in flights(arm).items():
        d = [float(x) - float(y) for x, y in zip(values, ref[key], strict=True)]
        out[key] = {**sample_summary(d), "ttest": paired_ttest(d)}
    return out


def gap_check(controllers: Mapping[str, str | Path], out: str | Path,
              conditions: FlightConditions | None = None, rows: Sequence[int] = (6, 7),
              flights_per_row: int = 4, seed: int = 0, rollout: RolloutConfig | None = None,
              workers: Workers = None, progress: bool = False) -> dict[str, Any]:
    """Fly each of ``controllers`` (name → run folder) on the same flights in rows with gaps,
    alone and watched, and compare them (`gap_arm` each).

    Args:
        controllers: one or more named run folders; the first is the reference the others'
            per-flight distances are paired with.
        out: the output folder: ``NAME/alone/``, ``NAME/watched/`` (the flights) and ``gaps.json``.
        conditions: what the flights share; default `FlightConditions` with ``missing_rate``
            `GAP_MISSING_RATE`. ``row`` is replaced by each of ``rows``.
        rows, flights_per_row, seed: which flights, each seeded by (seed, row, index).
        rollout: camera, drone and pilot (`RolloutConfig`; not recorded).
        workers, progress: as `run_flights`'.

    Returns:
        The report written to ``OUT/gaps.json``: ``arms`` (name → `gap_arm`), ``paired``
        (name → `paired_arms` against the reference).
    """
    if not controllers:
        raise OrchardNavError("eval gaps: name one or more controllers")
    if not rows or flights_per_row < 1:
        raise OrchardNavError(f"eval gaps: need one or more rows and flights ≥ 1, got rows={list(rows)}, "
                              f"flights={flights_per_row}")
    conditions = conditions or FlightConditions(missing_rate=GAP_MISSING_RATE)
    cfg = rollout or RolloutConfig(record=False)
    out = Path(out)
    flown: dict[str, dict[str, list[FlightResult]]] = {}
    for name, run in controllers.items():
        flown[name] = {}
        for arm, mode in MODES.items():
            specs = gap_specs(run, name, mode, conditions, rows, flights_per_row, seed)
            flown[name][arm] = run_flights(specs, cfg, out / name / arm, workers=workers, progress=progress,
                                           desc=f"gaps: {name}, {arm}")
    arms = {name: gap_arm(f["alone"], f["watched"]) for name, f in flown.items()}
    reference = next(iter(controllers))
    paired = {name: paired_arms(arms[name], arms[reference]) for name in controllers if name != reference}
    report = {"controllers": {n: str(Path(r).resolve()) for n, r in controllers.items()},
              "reference": reference, "missing_rate": conditions.missing_rate, "rows": [int(r) for r in rows],
              "flights_per_row": flights_per_row, "seed": seed, "arms": arms, "paired": paired}
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{REPORT_FILE}.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out / REPORT_FILE)
    return report
