"""Beyond the paper, per seed of a reproduction, pooled over the seeds into ``report.json``'s
``beyond``:

* `write_monitor`: ``W/seed_S/monitor/`` (``monitor.json``, ``monitor.png``, the monitor), the
  risk monitor fitted to the VAE loop's policies and judged on its flights
  (`orchardnav.imitation.monitor`). A loop whose flights cannot judge a monitor (too few
  take-overs, as in the tiny profile) gets a ``monitor.json`` that says why instead.
* `write_memory`: ``W/seed_S/vae-memory/``, the VAE loop again with a memory policy
  (``ReproduceProfile.memory``) from the same demonstrations, then ``W/seed_S/gaps/gaps.json``:
  both loops' last policies flown on the same flights in rows with missing trees
  (`orchardnav.eval.gaps`).

* `write_mission`: ``W/seed_S/mission/``, a row-end detector fitted on the VAE loop
  (`orchardnav.imitation.row_end`) and a whole block flown by the loop's last policy with it
  (`orchardnav.mission.block`): ``row_end.json``, ``mission.json``, ``mission.png``.

Each runs once per seed, after the seed is done, so a seed finished before they existed gets
them on a rerun.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.eval import gaps
from orchardnav.eval.backend import Workers
from orchardnav.eval.metrics import paired_ttest, sample_summary
from orchardnav.eval.rollout import RolloutConfig
from orchardnav.imitation.loop import run_dagger, write_json
from orchardnav.imitation.monitor import REPORT_FILE, monitor_loop
from orchardnav.imitation.plan import flight_specs, iteration_dir
from orchardnav.imitation.profile import with_memory
from orchardnav.imitation.row_end import DETECTOR_DIR, fit_row_end
from orchardnav.mission.block import MISSION_FILE
from orchardnav.models.monitor import SCORES
from orchardnav.report.profile import ReproduceProfile
from orchardnav.report.run import (
    DEMOS_DIR,
    controller_runs,
    loop_profile,
    read_json,
    seed_dir,
    share_demonstrations,
    share_vae,
    timed,
)

MONITOR_DIR = "monitor"
"""``W/seed_S/monitor/``: the seed's risk monitor and its report."""


def write_monitor(workdir: str | Path, seed: int, progress: bool = False) -> Path:
    """``W/seed_S/monitor/monitor.json``: `monitor_loop` on the seed's VAE loop, once (its wall
    time under ``risk monitor`` in ``timings.json``); ``{"error": why}`` when it cannot judge."""
    here = seed_dir(Path(workdir), seed)
    out = here / MONITOR_DIR
    path = out / REPORT_FILE
    if not path.is_file():
        with timed(here, "risk monitor"):
            try:
                monitor_loop(here / "vae", out, seed=seed, progress=progress)
            except OrchardNavError as exc:
                out.mkdir(parents=True, exist_ok=True)
                write_json(path, {"error": str(exc)})
    return path


def _held_out(reports: list[dict[str, Any]], score: str, key: str) -> list[float]:
    values = [r["scores"][score]["held_out"][key] for r in reports]
    return [float(v) for v in values if v is not None]


def pooled_monitor(workdir: Path, seeds: list[int]) -> dict[str, Any] | None:
    """The seeds' monitor reports: per score, `sample_summary` over the seeds of the held-out
    AUC, the share of take-overs foretold, the median lead time (s) and the false alarms per
    100 m; the alarm each seed chose; ``errors`` of the seeds that could not judge one. None
    unless every seed has a report."""
    paths = [seed_dir(workdir, s) / MONITOR_DIR / REPORT_FILE for s in seeds]
    if not paths or not all(p.is_file() for p in paths):
        return None
    docs = [read_json(p) for p in paths]
    reports = [d for d in docs if "error" not in d]
    errors = {str(s): d["error"] for s, d in zip(seeds, docs, strict=True) if "error" in d}
    if not reports:
        return {"scores": None, "alarms": [], "errors": errors}
    scores = {
        s: {key: sample_summary(_held_out(reports, s, key)) for key in
            ("auc", "foretold_fraction", "lead_time_s_median", "false_alarms_per_100m")}
        for s in SCORES
    }
    takeovers = [r["scores"][SCORES[0]]["held_out"]["takeovers"] for r in reports]
    return {"scores": scores, "alarms": [r["alarm"] for r in reports],
            "held_out_takeovers": [int(t) for t in takeovers],
            "horizon_s": float(np.mean([r["horizon_s"] for r in reports])),
            "false_alarm_budget_per_100m": reports[0]["false_alarm_budget_per_100m"],
            "errors": errors}


MEMORY_LOOP = "vae-memory"
"""``W/seed_S/vae-memory/``: the VAE loop with the memory policy."""
GAPS_DIR = "gaps"
"""``W/seed_S/gaps/``: both VAE loops' last policies in rows with gaps (``gaps.json``)."""
GAP_ARMS = ("vae", MEMORY_LOOP)
"""The gap flights' controllers, the reference first."""
ALONE_COUNTS = ("completed", "collisions", "collisions_at_gap")
WATCHED_RATES = ("failures_per_100m", "gap_failures_per_100m", "gap_failure_share", "gap_tick_share")
"""Per-seed values of the watched gap flights pooled over the seeds."""


def memory_loop_profile(profile: ReproduceProfile, seed: int):
    """The VAE loop of ``seed`` with the memory policy (`imitation.profile.with_memory`)."""
    return with_memory(loop_profile(profile, "vae", seed), profile.memory, profile.memory_stride)


def write_memory(workdir: str | Path, profile: ReproduceProfile, seed: int, workers: Workers = None,
                 progress: bool = False) -> Path | None:
    """``W/seed_S/gaps/gaps.json``: the memory policy's loop (from the seed's demonstrations and
    the VAE loop's iteration-0 VAE: the two loops differ in their policies only), then it and the
    VAE loop's last policy on the same flights with gaps, once (wall times under ``memory loop``
    and ``gap flights``); None when the profile has no memory (``memory`` 1). A report without
    the watched flights' per-flight counts is written again from its flights, none flown again."""
    if profile.memory < 2:
        return None
    here = seed_dir(Path(workdir), seed)
    path = here / GAPS_DIR / gaps.REPORT_FILE
    if path.is_file() and all("failures_by_flight" in a["watched"] for a in read_json(path)["arms"].values()):
        return path
    loop = memory_loop_profile(profile, seed)
    with timed(here, "memory loop"):
        share_demonstrations(here / DEMOS_DIR, here / MEMORY_LOOP, loop,
                             [s.key for s in flight_specs(loop, 0, None)])
        share_vae(here / "vae", here / MEMORY_LOOP)
        run_dagger(here / MEMORY_LOOP, loop, workers, progress)
    runs = {"vae": controller_runs(Path(workdir), profile, seed)["vae"],
            MEMORY_LOOP: iteration_dir(here / MEMORY_LOOP, profile.loop.iterations) / "policy"}
    rows = tuple(dict.fromkeys((*profile.training_rows, *profile.unseen_rows)))
    conditions = profile.loop.conditions.replace(missing_rate=profile.gap_missing_rate)
    cfg = RolloutConfig(sim=profile.loop.sim, pilot=profile.loop.pilot, record=False)
    with timed(here, "gap flights"):
        gaps.gap_check(runs, here / GAPS_DIR, conditions, rows, profile.gap_flights_per_row, seed, cfg,
                       workers, progress)
    return path


def pooled_memory(workdir: Path, seeds: list[int]) -> dict[str, Any] | None:
    """The seeds' gap flights: per controller, `sample_summary` over every seed's flights of the
    alone distance before a failure (m), and over the seeds of the watched failures per 100 m,
    the failures at a gap per 100 m, their share of the failures and the share of ticks at a
    gap. Then the memory policy less the VAE's: ``paired`` flight by flight over every seed's
    flights (`eval.gaps.paired_arms`), and ``seed_differences``, seed by seed, of the watched failures and
    failures at a gap per 100 m (`sample_summary` and `paired_ttest` over the seeds: the
    policies' own spread). None unless every seed has a report."""
    paths = [seed_dir(workdir, s) / GAPS_DIR / gaps.REPORT_FILE for s in seeds]
    if not paths or not all(p.is_file() for p in paths):
        return None
    docs = [read_json(p) for p in paths]

    arms = {}
    for name in GAP_ARMS:
        mine = [d["arms"][name] for d in docs]
        alone, watched = [a["alone"] for a in mine], [a["watched"] for a in mine]
        arms[name] = {
            "alone_distance_m": sample_summary([v for a in alone for v in a["distance_m"]["values"]]),
            **{f"alone_{k}": sum(a[k] for a in alone) for k in ALONE_COUNTS},
            **{f"watched_{k}": sum(w[k] for w in watched) for k in ("failures", "failures_at_gap")},
            **{k: sample_summary([float(w[k]) for w in watched if w[k] is not None]) for k in WATCHED_RATES},
        }
    pooled = {name: _pooled_arm([d["arms"][name] for d in docs]) for name in GAP_ARMS}
    paired = gaps.paired_arms(pooled[MEMORY_LOOP], pooled["vae"])
    differences = {}
    for k in ("failures_per_100m", "gap_failures_per_100m"):
        per_seed = [(d["arms"][MEMORY_LOOP]["watched"][k], d["arms"]["vae"]["watched"][k]) for d in docs]
        diff = [a - b for a, b in per_seed if a is not None and b is not None]
        differences[k] = {**sample_summary(diff), "ttest": paired_ttest(diff)}
    first = docs[0]
    return {"arms": arms, "paired": paired, "seed_differences": differences,
            "missing_rate": first["missing_rate"], "rows": first["rows"],
            "flights_per_row": first["flights_per_row"],
            "flights": sum(d["arms"]["vae"]["alone"]["flights"] for d in docs)}


def _pooled_arm(arms: list[dict[str, Any]]) -> dict[str, Any]:
    """The seeds' `eval.gaps.gap_arm` of one controller as one, their per-flight lists end to
    end (what `eval.gaps.paired_arms` reads; `write_memory` has brought every report up to date)."""
    distances = [v for a in arms for v in a["alone"]["distance_m"]["values"]]
    return {"alone": {"distance_m": {"values": distances}},
            "watched": {k: [v for a in arms for v in a["watched"][k]]
                        for k in ("failures_by_flight", "gap_failures_by_flight")}}


MISSION_DIR = "mission"
"""``W/seed_S/mission/``: the row-end detector and the whole-block mission."""


def write_mission(workdir: str | Path, profile: ReproduceProfile, seed: int, progress: bool = False) -> Path:
    """``W/seed_S/mission/mission.json``: a row-end detector fitted on the seed's VAE loop, then
    the block of ``profile.mission_preset`` flown by the loop's last policy with the pilot
    watching, once (wall times under ``row-end detector`` and ``block mission``)."""
    from orchardnav.mission.block import BlockConfig, fly_block, save_mission
    from orchardnav.mission.plan import PlanConfig
    from orchardnav.models.registry import load_controller
    from orchardnav.models.row_end import load_row_end

    here = seed_dir(Path(workdir), seed)
    out = here / MISSION_DIR
    path = out / MISSION_FILE
    if path.is_file():
        return path
    if not (out / DETECTOR_DIR / "model.safetensors").is_file():
        with timed(here, "row-end detector"):
            fit_row_end(here / "vae", out, seed=seed, progress=progress)
    conditions = profile.loop.conditions.replace(preset=profile.mission_preset, missing_rate=None,
                                                 protrude_rate=None, row_length=profile.mission_row_length)
    cfg = BlockConfig(conditions=conditions, plan=PlanConfig(lanes=profile.mission_lanes),
                      sim=profile.loop.sim, pilot=profile.loop.pilot)
    run = controller_runs(Path(workdir), profile, seed)["vae"]
    with timed(here, "block mission"):
        result, _ = fly_block(load_controller(run), load_row_end(out / DETECTOR_DIR), cfg, seed=seed,
                              progress=progress)
    return save_mission(result, conditions, out,
                        {"preset": profile.mission_preset, "speed": conditions.speed})


def pooled_mission(workdir: Path, seeds: list[int]) -> dict[str, Any] | None:
    """The seeds' row-end detectors (held-out AUC, where the flag rises, m before the row's end)
    and block missions (rows completed of planned, interventions per row, minutes, how each row
    ended), per seed and as `sample_summary` over the seeds. None unless every seed has flown one."""
    paths = [seed_dir(workdir, s) / MISSION_DIR / MISSION_FILE for s in seeds]
    if not paths or not all(p.is_file() for p in paths):
        return None
    missions = [read_json(p) for p in paths]
    detectors = [read_json(p.parent / "row_end.json") for p in paths]
    per_row = [m["interventions_per_row"] for m in missions if m["interventions_per_row"] is not None]
    return {
        "preset": missions[0]["preset"], "speed": missions[0]["speed"],
        "rows_planned": [m["rows_planned"] for m in missions],
        "rows_completed": [m["rows_completed"] for m in missions],
        "outcomes": [m["outcome"] for m in missions],
        "interventions_per_row": sample_summary(per_row),
        "time_min": sample_summary([m["time_s"] / 60 for m in missions]),
        "ended_by_camera": sum(m["ended_by_camera"] for m in missions),
        "ended_by_geofence": sum(m["ended_by_geofence"] for m in missions),
        "end_before_m": sample_summary([v for m in missions for v in m["end_before_m"]]),
        "row_end_auc": sample_summary([float(d["held_out"]["auc"]) for d in detectors
                                       if d["held_out"]["auc"] is not None]),
        "row_end_flag_m": sample_summary([v for d in detectors
                                          for v in d["held_out"]["flag_at_m_before_end"]["values"]]),
    }
