"""The flight plan of the imitation loop: which flights each iteration flies, under what conditions.

Iteration 0 is the pilot's: each training row demonstrated ``demo_flights_per_row`` times in
the demonstration seasons (plus ``vae_flights_per_row`` flights in every season that feed the VAE
only). Iterations ≥ 1 and the final flights are the agent's, under the pilot's watch: new flights
each time (their own seeds, start poses, disturbances and conditions, drawn from the iterations'
seasons), as the paper's iterations were. ``replay_flights`` flies the same flights every
iteration instead (the ablation). The evaluation flights (`eval_specs`) are the same for every
policy of a run and are never training flights.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from orchardnav.eval.rollout import FlightSpec
from orchardnav.imitation.profile import DaggerProfile

VAE_ONLY_TAG = "vae-only"
"""Tag of iteration-0 pilot flights that feed the VAE but not the demonstrations."""
DEMONSTRATOR = "expert"
"""The controller name of the pilot's demonstration flights (``EpisodeMeta.controller``)."""
FINAL = "final"
"""The name of the last policy's evaluation flights (in place of an iteration number)."""


def iteration_dir(workdir: Path, iteration: int | str) -> Path:
    """``W/iter_K`` (or ``W/final``)."""
    return Path(workdir) / (iteration if isinstance(iteration, str) else f"iter_{iteration}")


def condition_plan(
    profile: DaggerProfile, n: int, seed: list[int], rotate_every: int = 0,
    seasons: tuple[str, ...] | None = None, start: int = 0,
) -> list[tuple[str, str, str]]:
    """``n`` (season, time of day, weather) triples: the seasons in turn (``seasons``, default
    the profile's), and within each season its (time, weather) pairs in a shuffled order, so no
    pair repeats until all are used.

    ``rotate_every`` > 0 shifts the seasons by one after every that many triples: a plan of
    flights that cycles over the rows then flies each row in every season in turn, whatever the
    number of rows. ``start`` shifts them all by that many seasons (each iteration's new flights
    fly a row in the next season).
    """
    seasons = seasons or profile.seasons
    rng = np.random.default_rng(seed)
    pairs = [(t, w) for t in profile.times_of_day for w in profile.weathers]
    order = {s: rng.permutation(len(pairs)) for s in seasons}
    out = []
    for k in range(n):
        # the k-th flight of the plan is flight k % R of round k // R (R = rotate_every): each
        # round shifts every flight's season by one, whatever the number of seasons divides
        place, turn = (k % rotate_every, k // rotate_every) if rotate_every else (k, 0)
        season = seasons[(place + turn + start) % len(seasons)]
        out.append((season, *pairs[order[season][(k // len(seasons)) % len(pairs)]]))
    return out


def flight_seasons(profile: DaggerProfile, iteration: int) -> tuple[str, ...]:
    """The seasons the training flights of ``iteration`` are drawn from: the demonstration
    seasons at 0, the iterations' after it (the profile's seasons where those are empty)."""
    return (profile.demo_seasons if iteration == 0 else profile.iteration_seasons) or profile.seasons


FLIGHTS_PER_ITERATION_SEED = 20_000
"""Seed stride between the iterations' fresh flights (more flights per row than this would
reuse a seed)."""


def flight_specs(
    profile: DaggerProfile, iteration: int | str, controller_run: Path | None
) -> list[FlightSpec]:
    """The flights of one iteration: the pilot's (iteration 0) or the agent's under watch.

    Conditions vary across flights as in the paper, by `condition_plan` over `flight_seasons`;
    a row flown more than once is flown in another season each time. The agent's flights of
    iteration k (and ``"final"``, as iteration N + 1) are new: conditions and seeds from
    (profile seed, k, row, flight of the row). With ``replay_flights`` they leave k out, so
    every iteration and the final flights fly the same flights (``docs/learning.md``).
    """
    final = iteration == FINAL
    it = profile.iterations + 1 if final else int(iteration)
    if it == 0:
        return _demonstration_specs(profile)
    n = profile.eval_flights_per_row if final else profile.rollout_flights_per_row
    plan = [(r, j) for j in range(n) for r in profile.rows]
    drawn = 0 if profile.replay_flights else it
    # A plan's k-th conditions do not depend on its length, so with replayed flights every
    # iteration and the final flights read the same list.
    conditions = condition_plan(profile, len(plan), [profile.seed, 7, drawn] if drawn else [profile.seed, 7],
                                rotate_every=len(profile.rows), seasons=flight_seasons(profile, it),
                                start=drawn)
    base = 500_000 if profile.replay_flights else 100_000 + it * FLIGHTS_PER_ITERATION_SEED
    specs = []
    for (row, j), (season, tod, weather) in sorted(zip(plan, conditions, strict=True)):
        specs.append(FlightSpec(
            key=f"{FINAL if final else f'it{it}'}-r{row}-{j}", mode="shared", controller=str(controller_run),
            controller_name=profile.controller,
            conditions=profile.conditions.replace(row=row, season=season, time_of_day=tod, weather=weather),
            seed=profile.seed * 1_000_003 + base + row * 1_009 + j, iteration=min(it, profile.iterations + 1),
            tags=("eval",) if final else (),
        ))
    return specs


def _demonstration_specs(profile: DaggerProfile) -> list[FlightSpec]:
    """Iteration 0: each row's demonstrations in the demonstration seasons, then its VAE-only
    flights in every season (their own conditions plan)."""
    demos = [r for r in profile.rows for _ in range(profile.demo_flights_per_row)]
    vae = [r for r in profile.rows for _ in range(profile.vae_flights_per_row)]
    plans = (
        condition_plan(profile, len(demos), [profile.seed, 0], rotate_every=len(profile.rows),
                       seasons=flight_seasons(profile, 0)),
        condition_plan(profile, len(vae), [profile.seed, 0, 1], rotate_every=len(profile.rows)),
    )
    specs, counts = [], {}
    for i, (row, tags, cond) in enumerate(
            [(r, (), c) for r, c in zip(demos, plans[0], strict=True)]
            + [(r, (VAE_ONLY_TAG,), c) for r, c in zip(vae, plans[1], strict=True)]):
        j = counts[row] = counts.get(row, -1) + 1
        season, tod, weather = cond
        specs.append(FlightSpec(
            key=f"it0-r{row}-{j}{'-vae' if tags else ''}", mode="demonstrate", controller=None,
            # the pilot's flights name no learner: every controller's loop can share them
            controller_name=DEMONSTRATOR,
            conditions=profile.conditions.replace(row=row, season=season, time_of_day=tod, weather=weather),
            seed=profile.seed * 1_000_003 + i, iteration=0, tags=tags,
        ))
    return specs


EVAL_DIR = "eval"
"""``W/iter_K/eval/``: the evaluation flights of the policy fitted at iteration K."""
REFERENCE_DIR = "reference"
"""``W/reference/<name>/``: a reference controller (`DaggerProfile.eval_reference`) on the
evaluation flights."""
EVAL_MODES = ("watched", "alone")
"""How each evaluation flight is flown: under the pilot's watch (``shared``), and alone."""


def reference_dir(workdir: Path, name: str) -> Path:
    """``W/reference/<name>`` (``builtin:straight`` → ``straight``)."""
    return Path(workdir) / REFERENCE_DIR / name.removeprefix("builtin:").replace(":", "_")


def eval_rows(profile: DaggerProfile) -> tuple[int, ...]:
    """The rows the evaluation flights turn over."""
    return profile.eval_rows or profile.rows


def eval_specs(profile: DaggerProfile, iteration: int, controller_run: Path) -> list[FlightSpec]:
    """The evaluation flights of the policy fitted at ``iteration`` (`DaggerProfile.eval_flights`).

    Flight i flies row ``rows[i % len(rows)]`` of `eval_rows` (the training rows where it is
    empty); its conditions (every season) and seed depend on (profile seed, i) alone, so every
    policy of a run flies the same flights, and none of them is a training flight. Each is flown
    twice: watched (key ``ev-i-watched``) and alone (``ev-i-alone``).
    """
    n, rows = profile.eval_flights, eval_rows(profile)
    conditions = condition_plan(profile, n, [profile.seed, 11], rotate_every=len(rows))
    specs = []
    for i in range(n):
        row = rows[i % len(rows)]
        season, tod, weather = conditions[i]
        for how in EVAL_MODES:
            specs.append(FlightSpec(
                key=f"ev-{i}-{how}", mode="shared" if how == "watched" else "alone",
                controller=str(controller_run), controller_name=profile.controller,
                conditions=profile.conditions.replace(row=row, season=season, time_of_day=tod,
                                                      weather=weather),
                seed=profile.seed * 1_000_003 + 800_000 + i, iteration=iteration, tags=("eval", how),
            ))
    return specs


def reference_specs(profile: DaggerProfile, name: str) -> list[FlightSpec]:
    """The watched evaluation flights (`eval_specs`) flown by the reference controller ``name``
    (a built-in: it learns nothing, so one set of flights serves every policy of the run)."""
    return [dataclasses.replace(s, controller=name, controller_name=name, tags=("eval", "reference"))
            for s in eval_specs(profile, 0, Path(name)) if s.mode == "shared"]


def labelled(profile: DaggerProfile, tags: tuple[str, ...] | list[str]) -> bool:
    """Whether a flight with ``tags`` gives the policy demonstrations: every flight but the
    ``vae-only`` ones, which give frames alone unless ``profile.label_vae_flights``."""
    return profile.label_vae_flights or VAE_ONLY_TAG not in tags
