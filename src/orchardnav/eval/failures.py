"""Why and where the agent failed: its take-overs set against the orchard it flew.

Pure functions of saved flights (`FlightResult`) and the orchard's spec; nothing is flown. A
*failure* is a take-over by the pilot or a collision while the agent flew (``eval.metrics``);
each is recorded with the pilot's rules that held (``pilot.intervention.RULES``, or
``RULE_COLLISION``). Here each is classified by what lay around it: a gap in a tree line (a
missing tree), or the end of the row. World frame ENU as in ``world.spec``: x along the rows,
metres; tree line ``j`` at y = ``j * row_spacing``, lane ``k`` between lines ``k`` and ``k + 1``.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from orchardnav.eval.rollout import FlightResult
from orchardnav.pilot.intervention import RULE_COLLISION, RULES
from orchardnav.world.conditions import FlightConditions
from orchardnav.world.generate import OrchardOptions, make_orchard
from orchardnav.world.presets import PRESETS
from orchardnav.world.spec import SEASONS, TIMES_OF_DAY, WEATHERS, OrchardSpec

NEAR_MISSING_TREE_M = 3.0
"""A failure is near a missing tree when a missing slot lies within this along x, m."""
NEAR_ROW_END_M = 4.0
"""A failure is near the row's end when it is at most this before the row's last tree, m."""


@dataclass(frozen=True)
class FailureCause:
    """One failure of the agent and what lay around it."""

    key: str
    """The flight's key."""
    tick: int
    """Index of the failure in the flight's per-tick arrays."""
    x_m: float
    """Progress along the row from the flight's start, m."""
    x_world: float
    """The drone's world x at the failure, m."""
    rules: tuple[str, ...]
    """The take-over rules that held (``pilot.intervention.RULES``), or ``("collision",)``."""
    collision: bool
    """The agent flew into something (no take-over came in time)."""
    near_missing_tree: bool
    """A missing tree of either line bounding the lane is within ``near_m`` along x."""
    near_row_end: bool
    """The failure is at most ``end_m`` before the row's last tree, or past it."""
    season: str
    """Season of the orchard (the preset's default resolved)."""
    time_of_day: str
    """morning, noon or afternoon."""
    weather: str
    """sunny, cloudy or windy."""
    preset: str
    """Orchard preset."""
    row: int
    """Flight row (lane)."""

    def as_dict(self) -> dict[str, Any]:
        """Plain data for JSON (``rules`` a list)."""
        return {**dataclasses.asdict(self), "rules": list(self.rules)}


@functools.lru_cache(maxsize=8)
def _orchard(options: OrchardOptions) -> OrchardSpec:
    """The orchard ``options`` build, built once per options (a batch flies few orchards)."""
    return make_orchard(options)


def flight_orchard(conditions: FlightConditions) -> OrchardSpec:
    """The orchard a flight flew in (``make_orchard`` of its options, cached)."""
    return _orchard(conditions.orchard_options())


def resolved_season(conditions: FlightConditions) -> str:
    """The season a flight flew in: its own, or its preset's default."""
    return conditions.season or PRESETS[conditions.preset].default_season


def _line_x(spec: OrchardSpec, line: int) -> np.ndarray:
    """(M,) world x of the trunk feet of tree line ``line``, m."""
    return np.array([t.base[0] for t in spec.trees if t.row == line], dtype=np.float64)


def missing_tree_slots(spec: OrchardSpec, lane: int) -> np.ndarray:
    """Where the two tree lines bounding lane ``lane`` miss a tree.

    Trees are planted in slots x = i · ``tree_spacing``, i = 0 … ``row_length / tree_spacing``
    (``world.generate``: a row runs from x = 0 to ``row_length``, its last slot); a missing tree
    is skipped, the others are jittered by ≈ 0.1 m. A slot with no trunk of its line within half
    a spacing along x is missing. The spec holds every field this needs.

    Args:
        spec: the orchard.
        lane: flight row, 0 … ``spec.n_lanes - 1``.

    Returns:
        (M,) world x of the missing slots, m, sorted; one per missing tree (a slot empty on
        both lines appears twice).

    Raises:
        OrchardNavError: ``lane`` is not a row of this orchard.
    """
    spec.lane_center_y(lane)  # names the rows that exist
    n_slots = int(round(spec.row_length / spec.tree_spacing)) + 1
    slots = np.arange(n_slots) * spec.tree_spacing  # (S,)
    missing = []
    for line in (lane, lane + 1):
        xs = _line_x(spec, line)
        if xs.size == 0:
            missing.append(slots)
            continue
        gap = np.min(np.abs(slots[:, None] - xs[None, :]), axis=1)  # (S,)
        missing.append(slots[gap >= spec.tree_spacing / 2])
    return np.sort(np.concatenate(missing))


def row_end_x(spec: OrchardSpec, lane: int) -> float:
    """World x of the last tree standing on either line bounding lane ``lane``, m
    (``row_length`` when both lines are empty)."""
    xs = np.concatenate([_line_x(spec, lane), _line_x(spec, lane + 1)])
    return float(xs.max()) if xs.size else float(spec.row_length)


def failure_causes(
    result: FlightResult,
    spec: OrchardSpec | None = None,
    near_m: float = NEAR_MISSING_TREE_M,
    end_m: float = NEAR_ROW_END_M,
) -> list[dict[str, Any]]:
    """Each failure of a flight (``result.takeovers``), classified (`FailureCause.as_dict`).

    Args:
        result: a flown flight; its take-over ticks index ``result.xy_world``.
        spec: the orchard it flew; None: built from ``result.spec.conditions`` (cached).
        near_m: how close a missing tree counts, along x, m.
        end_m: how far before the row's last tree counts as its end, m.

    Returns:
        One dict per take-over, in flight order; empty for a flight without failures.

    Raises:
        ValueError: a take-over's tick lies outside the flight's track.
    """
    if not result.takeovers:
        return []
    c = result.spec.conditions
    spec = spec if spec is not None else flight_orchard(c)
    slots = missing_tree_slots(spec, c.row)
    end = row_end_x(spec, c.row)
    n = len(result.xy_world)
    causes = []
    for t in result.takeovers:
        tick = int(t["tick"])
        if not 0 <= tick < n:
            raise ValueError(f"flight {result.spec.key}: take-over tick {tick} outside its {n} ticks")
        x = float(result.xy_world[tick, 0])
        rules = tuple(t["rules"])
        causes.append(FailureCause(
            key=result.spec.key, tick=tick, x_m=float(t["x_m"]), x_world=x, rules=rules,
            collision=RULE_COLLISION in rules,
            near_missing_tree=bool(np.any(np.abs(slots - x) <= near_m)),
            near_row_end=x >= end - end_m,
            season=spec.season, time_of_day=spec.time_of_day, weather=spec.weather,
            preset=spec.preset, row=c.row,
        ).as_dict())
    return causes


def failure_summary(
    results: Sequence[FlightResult], near_m: float = NEAR_MISSING_TREE_M, end_m: float = NEAR_ROW_END_M
) -> dict[str, Any]:
    """Counts of a batch's failures by cause and by condition (plain numbers for JSON).

    A failure counts under every rule that held (``by_rule`` sums to at least ``failures`` less
    ``collisions``); collisions are counted in ``collisions``, not in ``by_rule``. Every rule,
    season, time of day and weather has a key, zero when nothing failed there.

    A flight whose metrics count more failures than it has take-over records (a result file
    from before they were kept) is warned about; only its recorded failures count.

    Args:
        results: the flights (each orchard is built once).
        near_m: see `failure_causes`.  end_m: see `failure_causes`.

    Returns:
        ``flights``, ``failures``, ``distance_m`` (total distance flown, m), ``failures_per_100m``
        (None when nothing was flown), ``near_missing_tree``, ``near_row_end``, ``collisions``,
        ``by_rule``, ``by_season``, ``by_time_of_day``, ``by_weather`` (failures each), and
        ``by_season_time_of_day`` / ``distance_by_season_time_of_day`` (``{season: {time: n or m}}``,
        for failures per 100 m under each light and season).
    """
    unrecorded = [r.spec.key for r in results if int(r.metrics.get("failures", 0)) > len(r.takeovers)]
    if unrecorded:
        warnings.warn(f"flights {unrecorded} failed more often than their take-overs record (flown before "
                      f"take-overs were kept?): their failures are left out", stacklevel=2)
    causes = [f for r in results for f in failure_causes(r, near_m=near_m, end_m=end_m)]
    distance = float(sum(float(r.metrics["distance_m"]) for r in results))
    by_rule = dict.fromkeys(RULES, 0)
    for f in causes:
        for rule in f["rules"]:
            if rule != RULE_COLLISION:
                by_rule[rule] = by_rule.get(rule, 0) + 1
    grid = {s: dict.fromkeys(TIMES_OF_DAY, 0) for s in SEASONS}
    grid_m = {s: dict.fromkeys(TIMES_OF_DAY, 0.0) for s in SEASONS}
    for r in results:
        c = r.spec.conditions
        grid_m[resolved_season(c)][c.time_of_day] += float(r.metrics["distance_m"])
    for f in causes:
        grid[f["season"]][f["time_of_day"]] += 1

    def count(field_name: str, keys: Sequence[str]) -> dict[str, int]:
        out = dict.fromkeys(keys, 0)
        for f in causes:
            out[f[field_name]] = out.get(f[field_name], 0) + 1
        return out

    return {
        "flights": len(results),
        "failures": len(causes),
        "distance_m": distance,
        "failures_per_100m": 100.0 * len(causes) / distance if distance > 0 else None,
        "near_missing_tree": sum(f["near_missing_tree"] for f in causes),
        "near_row_end": sum(f["near_row_end"] for f in causes),
        "collisions": sum(f["collision"] for f in causes),
        "by_rule": by_rule,
        "by_season": count("season", SEASONS),
        "by_time_of_day": count("time_of_day", TIMES_OF_DAY),
        "by_weather": count("weather", WEATHERS),
        "by_season_time_of_day": grid,
        "distance_by_season_time_of_day": grid_m,
    }
