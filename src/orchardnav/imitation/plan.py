"""The flight plan of the imitation loop: which flights each iteration flies, under what conditions.

Iteration 0 is the pilot's: each training row demonstrated ``demo_flights_per_row`` times (plus
``vae_flights_per_row`` flights that feed the VAE only). Iterations ≥ 1 and the final evaluation
are the agent's, under the pilot's watch, and fly the same rows under the same conditions and
seeds every time (a paired comparison: what changes from one iteration to the next is the
policy).
"""

from __future__ import annotations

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
    profile: DaggerProfile, n: int, seed: list[int], rotate_every: int = 0
) -> list[tuple[str, str, str]]:
    """``n`` (season, time of day, weather) triples: the seasons in turn, and within each season
    its (time, weather) pairs in a shuffled order, so no pair repeats until all are used.

    ``rotate_every`` > 0 shifts the seasons by one after every that many triples: a plan of
    flights that cycles over the rows then flies each row in every season in turn, even when
    the number of rows is a multiple of the number of seasons.
    """
    rng = np.random.default_rng(seed)
    pairs = [(t, w) for t in profile.times_of_day for w in profile.weathers]
    order = {s: rng.permutation(len(pairs)) for s in profile.seasons}
    out = []
    for k in range(n):
        shift = k // rotate_every if rotate_every else 0
        season = profile.seasons[(k + shift) % len(profile.seasons)]
        out.append((season, *pairs[order[season][(k // len(profile.seasons)) % len(pairs)]]))
    return out


def flight_specs(
    profile: DaggerProfile, iteration: int | str, controller_run: Path | None
) -> list[FlightSpec]:
    """The flights of one iteration: the pilot's (iteration 0) or the agent's under watch.

    Conditions vary across flights as in the paper, by `condition_plan`; a row flown more than
    once is flown in another season each time. The agent's flights
    take their conditions and seed from (profile seed, row, flight of the row) alone, so every
    iteration and the final evaluation fly the same flights (``docs/dagger.md`` says why).
    """
    final = iteration == FINAL
    it = profile.iterations + 1 if final else int(iteration)
    demonstrating = it == 0 and not final
    plan: list[tuple[int, str, tuple[str, ...]]] = []
    if demonstrating:
        for r in profile.rows:
            plan += [(r, "demonstrate", ())] * profile.demo_flights_per_row
        for r in profile.rows:
            plan += [(r, "demonstrate", (VAE_ONLY_TAG,))] * profile.vae_flights_per_row
    else:
        n = profile.eval_flights_per_row if final else profile.rollout_flights_per_row
        for r in profile.rows:
            plan += [(r, "shared", ("eval",) if final else ())] * n
    # A plan's k-th conditions do not depend on its length, so the agent's flights of every
    # iteration and of the final evaluation read the same list.
    conditions = condition_plan(profile, len(plan), [profile.seed, 0 if demonstrating else 7],
                                rotate_every=len(profile.rows))
    specs, counts = [], {}
    for i, (row, mode, tags) in enumerate(plan):
        j = counts[row] = counts.get(row, -1) + 1
        key = f"{FINAL if final else f'it{it}'}-r{row}-{j}{'-vae' if tags == (VAE_ONLY_TAG,) else ''}"
        if demonstrating:
            (season, tod, weather), seed = conditions[i], profile.seed * 1_000_003 + i
        else:  # the same flight every iteration
            season, tod, weather = conditions[j * len(profile.rows) + profile.rows.index(row)]
            seed = profile.seed * 1_000_003 + 500_000 + row * 1_009 + j
        specs.append(FlightSpec(
            key=key, mode=mode, controller=None if mode == "demonstrate" else str(controller_run),
            # the pilot's flights name no learner: every controller's loop can share them
            controller_name=DEMONSTRATOR if mode == "demonstrate" else profile.controller,
            conditions=profile.conditions.replace(row=row, season=season, time_of_day=tod, weather=weather),
            seed=seed, iteration=min(it, profile.iterations + 1), tags=tags,
        ))
    return specs


EVAL_DIR = "eval"
"""``W/iter_K/eval/``: the evaluation flights of the policy fitted at iteration K."""
EVAL_MODES = ("watched", "alone")
"""How each evaluation flight is flown: under the pilot's watch (``shared``), and alone."""


def eval_specs(profile: DaggerProfile, iteration: int, controller_run: Path) -> list[FlightSpec]:
    """The evaluation flights of the policy fitted at ``iteration`` (`DaggerProfile.eval_flights`).

    Flight i flies row ``rows[i % len(rows)]``; its conditions and seed depend on (profile seed,
    i) alone, so every policy of a run flies the same flights, and none of them is a training
    flight. Each is flown twice: watched (key ``ev-i-watched``) and alone (``ev-i-alone``).
    """
    n = profile.eval_flights
    conditions = condition_plan(profile, n, [profile.seed, 11], rotate_every=len(profile.rows))
    specs = []
    for i in range(n):
        row = profile.rows[i % len(profile.rows)]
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
