"""The evaluation flights of a reproduction (paper, Sec. 5.2), after the loops.

Three experiments, each flown by every controller it names on exactly the same flights (rows,
conditions and seeds depend on the profile's seed and the flight's index alone, never on the
controller: a paired comparison), the pilot watching:

* ``distance``: the training rows and the unseen rows of the mixed orchard, ``distance_flights``
  each, weather and time of day varied (sunny, cloudy, windy; morning, afternoon);
* ``orchards``: the unseen walnut and almond orchards, two rows, morning and afternoon;
* ``speeds``: the unseen rows at each forward speed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchardnav.eval.rollout import FlightSpec
from orchardnav.report.profile import ReproduceProfile

PLACES = ("training_rows", "unseen_rows")
"""The places of the distance experiment (mixed orchard)."""


def _seed(profile_seed: int, section: int, i: int) -> int:
    return profile_seed * 1_000_003 + 900_000 + section * 10_007 + i


def distance_specs(profile: ReproduceProfile, seed: int, place: str, controller: str,
                   run: Path) -> list[FlightSpec]:
    """``distance_flights`` flights of ``controller`` in ``place`` (one of `PLACES`): row
    ``rows[i % len(rows)]``; the (weather, time of day) pairs in a shuffled order, repeated;
    the seasons of the loop in turn."""
    rows = profile.training_rows if place == "training_rows" else profile.unseen_rows
    loop = profile.loop
    pairs = [(w, t) for w in profile.distance_weathers for t in profile.distance_times]
    order = np.random.default_rng([seed, 21, PLACES.index(place)]).permutation(len(pairs))
    specs = []
    for i in range(profile.distance_flights):
        weather, tod = pairs[order[i % len(pairs)]]
        conditions = loop.conditions.replace(
            row=rows[i % len(rows)], season=loop.seasons[i % len(loop.seasons)], weather=weather,
            time_of_day=tod)
        specs.append(_spec(f"{i:02d}-r{conditions.row}", controller, run, conditions,
                           _seed(seed, 1 + PLACES.index(place), i), loop.iterations, place))
    return specs


def orchard_specs(profile: ReproduceProfile, seed: int, preset: str, controller: str,
                  run: Path) -> list[FlightSpec]:
    """``orchard_flights_per_row`` flights per row of the unseen ``preset`` orchard, in its own
    season (the presets' late spring), times of day alternating morning/afternoon and starting
    with the other one in the next row."""
    loop = profile.loop
    specs = []
    for r, row in enumerate(profile.orchard_rows):
        for j in range(profile.orchard_flights_per_row):
            tod = profile.distance_times[(r + j) % len(profile.distance_times)]
            conditions = loop.conditions.replace(
                preset=preset, row=row, season=None, time_of_day=tod, weather="sunny",
                row_length=profile.orchard_row_length)
            index = r * profile.orchard_flights_per_row + j
            specs.append(_spec(f"{index:02d}-r{row}", controller, run, conditions,
                               _seed(seed, 3 + profile.orchards.index(preset), index), loop.iterations,
                               preset))
    return specs


def speed_specs(profile: ReproduceProfile, seed: int, speed: float, controller: str,
                run: Path) -> list[FlightSpec]:
    """``speed_flights_per_row`` flights per unseen row at forward speed ``speed``, m/s; the
    same flights at every speed but for the speed."""
    loop = profile.loop
    specs = []
    for r, row in enumerate(profile.unseen_rows):
        for j in range(profile.speed_flights_per_row):
            index = r * profile.speed_flights_per_row + j
            conditions = loop.conditions.replace(
                row=row, speed=float(speed), season=loop.seasons[index % len(loop.seasons)],
                time_of_day=profile.distance_times[index % len(profile.distance_times)])
            specs.append(_spec(f"{index:02d}-r{row}", controller, run, conditions,
                               _seed(seed, 9, index), loop.iterations, f"speed-{speed:g}"))
    return specs


def _spec(key: str, controller: str, run: Path, conditions, seed: int, iteration: int,
          tag: str) -> FlightSpec:
    return FlightSpec(key=key, mode="shared", controller=str(run), controller_name=controller,
                      conditions=conditions, seed=seed, iteration=iteration, tags=("report", tag))


def sections(profile: ReproduceProfile) -> list[tuple[str, str, tuple[str, ...]]]:
    """Every (experiment, part, controllers) the report flies, e.g. ``("distance",
    "unseen_rows", (vae, …))``; ``dronet-pretrained`` flies the distance experiment only, as in
    the paper."""
    trained = profile.trained
    flying = profile.controllers
    out = [("distance", place, flying) for place in PLACES]
    out += [("orchards", preset, trained) for preset in profile.orchards]
    out += [("speeds", f"{s:g}", trained) for s in profile.speeds]
    return out


def section_specs(profile: ReproduceProfile, seed: int, experiment: str, part: str, controller: str,
                  run: Path) -> list[FlightSpec]:
    """The flights of one `sections` entry for ``controller`` (its run folder ``run``)."""
    if experiment == "distance":
        return distance_specs(profile, seed, part, controller, run)
    if experiment == "orchards":
        return orchard_specs(profile, seed, part, controller, run)
    if experiment == "speeds":
        return speed_specs(profile, seed, float(part), controller, run)
    raise ValueError(f"unknown experiment {experiment!r}")

