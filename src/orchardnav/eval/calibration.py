"""The instrument's calibration: does the simulated pilot, in these orchards, tell a bad
controller from a good one, and never let a tree be hit?

Per preset and season it flies the pilot alone (does it complete every row, without a
collision?) and each built-in reference controller (`orchardnav.models.builtin`: never steering,
weaving, a random walk) with the pilot watching: its intervention rate, the distance flown
between failures, and its collisions, which must be 0. A place where a reference controller
needs the pilot about as little as the pilot's own flying does not separate bad from good: the
table says so (`separates`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from orchardnav.data.schema import write_json_atomic
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers
from orchardnav.eval.metrics import pooled_metrics
from orchardnav.eval.rollout import FlightSpec, RolloutConfig, run_flights
from orchardnav.lock import FolderLock
from orchardnav.models.builtin import builtin_controller, is_builtin
from orchardnav.paths import make_folder
from orchardnav.world.conditions import FlightConditions
from orchardnav.world.presets import PRESETS
from orchardnav.world.spec import SEASONS

REFERENCES = ("builtin:straight", "builtin:weave", "builtin:random")
"""The reference controllers flown by default."""
PILOT = "pilot"
"""The pilot flying alone, in the table."""
REPORT_FILE = "calibration.json"
TABLE_FILE = "calibration.md"
SEPARATES = 0.05
"""A reference controller's intervention rate must exceed this for its place to separate it
from a good one (a good controller needs the pilot less than 5 % of the time)."""


def _specs(presets: Sequence[str], seasons: Sequence[str], controllers: Sequence[str],
           rows: Sequence[int] | None, flights: int, base: FlightConditions,
           seed: int) -> list[tuple[tuple[str, str, str], FlightSpec]]:
    """Every flight, with its (preset, season, who) group."""
    out = []
    for preset in presets:
        lanes = PRESETS[preset].n_tree_rows - 1
        flown = list(range(lanes)) if rows is None else [r for r in rows if 0 <= r < lanes]
        if not flown:
            raise OrchardNavError(f"--rows {','.join(map(str, rows or []))}: the {preset} orchard has rows 0 "
                                  f"to {lanes - 1}")
        for season in seasons:
            for who in (PILOT, *controllers):
                for row in flown:
                    for j in range(flights):
                        c = base.replace(preset=preset, season=season, row=row)
                        key = f"{preset}-{season}-{who.removeprefix('builtin:').replace(':', '_')}-r{row}-{j}"
                        spec = FlightSpec(key=key, mode="demonstrate" if who == PILOT else "shared",
                                          controller=None if who == PILOT else who,
                                          controller_name=who, conditions=c,
                                          seed=seed * 1_000_003 + 7919 * row + 101 * j, tags=("calibration",))
                        out.append(((preset, season, who), spec))
    return out


def calibrate(out: str | Path, presets: Sequence[str] = tuple(PRESETS), seasons: Sequence[str] = SEASONS,
              controllers: Sequence[str] = REFERENCES, rows: Sequence[int] | None = None, flights: int = 1,
              conditions: FlightConditions | None = None, seed: int = 0, rollout: RolloutConfig | None = None,
              workers: Workers = None, progress: bool = True) -> dict[str, Any]:
    """Fly the calibration (module docstring) into ``out``; resumable (finished flights are read
    back). Every flight of a (preset, season, row, index) is flown with the same seed by each
    controller and the pilot.

    Args:
        out: folder for ``calibration.json``, ``calibration.md`` and the flights.
        presets, seasons: the places.
        controllers: the reference controllers (``builtin:…``; a trained run folder works too).
        rows: lanes flown in each preset (None: every lane).
        flights: flights per row and controller.
        conditions: the rest of each flight's conditions (speed, row length, …).
        seed: seeds the flights.
        rollout: camera and pilot (default: the default pilot, 128 px, not recorded).
        workers: processes.
        progress: a progress bar.

    Returns:
        The report (also ``out/calibration.json``): per group, the pooled metrics.
    """
    unknown = [p for p in presets if p not in PRESETS] + [s for s in seasons if s not in SEASONS]
    if unknown or not presets or not seasons or flights < 1:
        raise OrchardNavError(f"calibration: unknown presets/seasons {unknown} or no place/flight "
                              f"(presets {PRESETS and list(PRESETS)}, seasons {list(SEASONS)}, flights ≥ 1)")
    for c in controllers:
        if is_builtin(c):
            builtin_controller(c)
    base = conditions or FlightConditions(row_length=30.0)
    groups = _specs(presets, seasons, controllers, rows, flights, base, seed)
    out = Path(out)
    make_folder(out, "folder", "--out")
    with FolderLock(out, "calibration output"):
        results = run_flights([s for _, s in groups], rollout or RolloutConfig(record=False), out,
                              workers=workers, progress=progress, desc="calibration flights")
    by_group: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for (group, _), r in zip(groups, results, strict=True):
        by_group.setdefault(group, []).append(r.metrics)
    table = []
    for (preset, season, who), metrics in by_group.items():
        row = {"preset": preset, "season": season, "who": who, "flights": len(metrics),
               "completed": sum(m.get("outcome") == "complete" for m in metrics),
               "collisions": sum(m.get("outcome") == "collision" for m in metrics)}
        if who == PILOT:
            row |= {"intervention_rate": None, "distance_between_failures_m": None, "separates": None}
        else:
            pooled = pooled_metrics(metrics)
            rate = float(pooled["intervention_rate"])
            row |= {"intervention_rate": rate, "separates": rate > SEPARATES,
                    "distance_between_failures_m": _finite(pooled.get("mean_distance_between_failures_m"))}
        table.append(row)
    report = {"conditions": {"speed": base.speed, "row_length": base.row_length, "height": base.height},
              "seed": seed, "flights_per_row": flights, "rows": None if rows is None else list(rows),
              "table": table,
              "collisions_watched": sum(t["collisions"] for t in table if t["who"] != PILOT),
              "pilot_alone_collisions": sum(t["collisions"] for t in table if t["who"] == PILOT)}
    write_json_atomic(out / REPORT_FILE, report)
    _write(out / TABLE_FILE, markdown(report))
    return report


def _finite(v: Any) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _write(path: Path, text: str) -> None:
    """``text`` into ``path`` through a temporary name (`data.schema.write_json_atomic` is JSON's)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def markdown(report: dict[str, Any]) -> str:
    """The report as a Markdown table: one line per preset, season and who flew."""
    lines = ["| preset | season | flown by | flights | completed | collisions | pilot's share of ticks | "
             "m between failures | separates |", "|---|---|---|---|---|---|---|---|---|"]
    for t in report["table"]:
        dist = "–" if t["distance_between_failures_m"] is None else f"{t['distance_between_failures_m']:.1f}"
        sep = "" if t["separates"] is None else ("yes" if t["separates"] else "**no**")
        who = "the pilot alone" if t["who"] == PILOT else f"`{t['who']}`, watched"
        share = "–" if t["intervention_rate"] is None else f"{100 * t['intervention_rate']:.1f} %"
        lines.append(f"| {t['preset']} | {t['season']} | {who} | {t['flights']} | {t['completed']} | "
                     f"{t['collisions']} | {share} | {dist} | {sep} |")
    return "\n".join(lines) + "\n"
