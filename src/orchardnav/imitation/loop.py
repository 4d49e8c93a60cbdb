"""Intervention-based imitation learning (HG-DAgger; paper, Sec. 3.1 and Algorithm 1).

Iteration 0: the simulated pilot flies the training rows of the ``mixed`` orchard in varied
seasons, weather and times of day; every frame trains the VAE, the demonstration flights' ticks
are the initial demonstrations, and the policy is fitted on them. Iterations 1…N: the policy
flies the training rows while the pilot watches and takes over when the flight becomes unsafe;
every tick is recorded, only the pilot's join the demonstrations, and the policy is refitted
on all of them (the VAE too with ``retrain_vae``).

One iteration is the four functions of `imitation.steps` (roll out → label → aggregate → fit);
`run_dagger` strings them together, resumably: each step leaves a marker file, a killed run
rerun on the same workdir skips what is done, and a finished workdir is never rewritten.

Workdir layout::

    W/profile.yaml        the profile (refused if a rerun asks for another)
    W/dataset/            the flight dataset: every iteration's episodes (tag ``flight:<key>``)
    W/iter_K/flights/     per flight: <key>.json (spec, metrics), <key>.npz (track)
    W/iter_K/aggregate.json, vae/ (iteration 0), policy/, metrics.json, maps/<key>.png
    W/iter_K/eval/        with eval_flights: the policy fitted at K flown watched and alone
    W/final/              the last policy's training-row flights (new ones; evaluation, not aggregated)
    W/reference/<name>/   with eval_reference: a built-in controller on the evaluation flights, watched
    W/summary.json        written last: intervention rate per iteration; its presence = finished
    W/intervention_rate.png, W/commands.png
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from orchardnav.config import INSTRUMENT_VERSION, load_yaml, save_yaml, to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers, as_backend
from orchardnav.eval.metrics import alone_metrics, command_histogram, pooled_metrics
from orchardnav.eval.plots import command_histograms, flight_map, intervention_boxplot
from orchardnav.eval.rollout import Flier, FlightResult
from orchardnav.imitation.plan import EVAL_DIR, FINAL, iteration_dir, reference_dir
from orchardnav.imitation.profile import DaggerProfile
from orchardnav.imitation.steps import aggregate, evaluate_policy, evaluate_reference, fit, label, roll_out
from orchardnav.lock import LOCK_NAME, FolderLock
from orchardnav.paths import make_folder, resolved_path, stored_path
from orchardnav.progress import progress_bar

log = logging.getLogger(__name__)

PROFILE_FILE = "profile.yaml"
SUMMARY_FILE = "summary.json"
PILOT_FILE = "pilot.json"
"""``W/pilot.json``: ``{"pilot": "human:keyboard"}`` in a workdir a person flies (`imitation.human`)."""


# -- metrics and pictures ------------------------------------------------------------------------


def flight_entry(r: FlightResult) -> dict[str, Any]:
    """One flight in a metrics JSON: its key and conditions, then its metrics."""
    c = r.spec.conditions
    return {"key": r.spec.key, "row": c.row, "season": c.season, "time_of_day": c.time_of_day,
            "weather": c.weather, **r.metrics}


def iteration_metrics(results: list[FlightResult], counts: dict[str, int] | None = None) -> dict[str, Any]:
    """An iteration's metrics JSON: pooled and per-flight (``eval.metrics``)."""
    agent = [r for r in results if r.spec.mode != "demonstrate"]
    doc: dict[str, Any] = {
        "flights": [flight_entry(r) for r in results],
        "commands": command_histogram(np.concatenate([r.commands for r in results]),
                                      np.concatenate([r.pilot for r in results])),
    }
    if agent:
        doc["rollouts"] = pooled_metrics([r.metrics for r in agent])
    if counts is not None:
        doc["labels"] = counts
    return doc


def eval_metrics(results: list[FlightResult], training_rows: tuple[int, ...] = ()) -> dict[str, Any]:
    """A policy's evaluation metrics JSON: its watched flights pooled (and, where some fly rows
    outside ``training_rows``, pooled over the training rows and over the unseen rows apart),
    its flights alone."""
    watched = [r for r in results if r.spec.mode == "shared"]
    alone = [r for r in results if r.spec.mode == "alone"]
    doc = {
        "flights": [flight_entry(r) for r in results],
        "watched": pooled_metrics([r.metrics for r in watched]),
    }
    seen = [r for r in watched if r.spec.conditions.row in training_rows]
    unseen = [r for r in watched if r.spec.conditions.row not in training_rows]
    if training_rows and seen and unseen:
        doc["watched_training_rows"] = pooled_metrics([r.metrics for r in seen])
        doc["watched_unseen_rows"] = pooled_metrics([r.metrics for r in unseen])
    if alone:
        doc["alone"] = alone_metrics([r.metrics for r in alone])
    return doc


def draw_maps(results: list[FlightResult], folder: Path) -> None:
    """A top-down map per flight (the pilot's segments red, the agent's blue)."""
    folder.mkdir(parents=True, exist_ok=True)
    for r in results:
        path = folder / f"{r.spec.key}.png"
        if not path.exists():
            # Drawn aside, then renamed: a map cut by a kill would otherwise stay truncated, as an
            # existing map is not drawn again.
            tmp = folder / f".{r.spec.key}.tmp.png"
            flight_map(r, tmp)
            os.replace(tmp, path)


def write_json(path: Path, doc: Any) -> None:
    """``doc`` as JSON at ``path``, written aside and renamed (a kill leaves no half file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)


# -- orchestration ------------------------------------------------------------------------------


def check_workdir(workdir: Path, profile: DaggerProfile) -> bool:
    """Save the profile in a new workdir or check a rerun asks for the same; True if finished."""
    workdir.mkdir(parents=True, exist_ok=True)
    if not holds_profile(workdir, profile):
        save_yaml(profile, workdir / PROFILE_FILE)
    return (workdir / SUMMARY_FILE).exists()


def holds_profile(workdir: Path, profile: Any, what: str = "an imitation-loop workdir") -> bool:
    """True if ``workdir`` holds a run of ``profile`` (its ``profile.yaml``; any frozen config
    dataclass), False if it is empty; refuses another profile's run or a folder of other
    things, naming it ``what``. Reads only."""
    path = workdir / PROFILE_FILE
    if path.exists():
        made_with = instrument_of(path)
        wanted = getattr(profile, "instrument", made_with)
        if made_with != wanted:
            raise OrchardNavError(
                f"{workdir}: made with measuring instrument {made_with} (the simulated pilot and the "
                f"orchards of an older orchardnav), not {wanted}: its numbers would not compare; pick "
                f"another --workdir")
        saved = load_yaml(type(profile), path)
        if to_dict(saved) != to_dict(profile):
            a, b = to_dict(saved), to_dict(profile)
            diff = sorted(k for k in a if a[k] != b.get(k))
            raise OrchardNavError(
                f"{workdir}: holds a run of another profile (differs in {diff}); rerun with the "
                f"same settings to continue it, or pick another --workdir"
            )
        return True
    # A fresh workdir may hold its writer's lock, the profile's temporary file when a kill cut
    # the profile's first save, and the mark of a person's workdir.
    if any(p.name not in (LOCK_NAME, f"{PROFILE_FILE}.tmp", PILOT_FILE) for p in workdir.iterdir()):
        raise OrchardNavError(f"{workdir}: not empty and not {what}")
    return False


def instrument_of(profile_file: Path) -> int:
    """The instrument version a saved profile names (1: one saved before versions were kept)."""
    try:
        raw = yaml.safe_load(profile_file.read_text()) or {}
    except (OSError, yaml.YAMLError):
        return INSTRUMENT_VERSION  # unreadable: load_yaml names the fault
    return int(raw.get("instrument", 1)) if isinstance(raw, dict) else INSTRUMENT_VERSION


def run_dagger(
    workdir: str | Path,
    profile: DaggerProfile,
    workers: Workers = None,
    progress: bool = True,
    stop_after: int | None = None,
    flier: Flier | None = None,
) -> dict[str, Any]:
    """Run (or continue) the imitation loop in ``workdir``; returns the summary.

    ``workers``: roll-out processes (default: one per core), or a `Backend` (flights on Ray).
    ``flier``: who flies the pilot's and the watched flights (a person: `imitation.human`);
    None: the simulated pilot.

    One process writes a workdir at a time (`FolderLock`): a second run on a workdir being
    written is refused, naming the writer's PID, and changes nothing. A workdir that already
    holds a finished run is left as it is (not even locked) and its summary returned.

    ``stop_after`` = K runs iterations 0…K only and returns the summary so far (unfinished: no
    ``summary.json``); a later call goes on from there. `orchardnav.report` steps several
    controllers' loops through their iterations this way, in turn.
    """
    workdir = Path(workdir)
    as_backend(workers)
    # Refusals and a finished workdir first, reading only: no lock file is left where no run goes.
    if workdir.is_dir() and holds_profile(workdir, profile) and (workdir / SUMMARY_FILE).is_file():
        log.info("%s: already finished; nothing to do", workdir)
        return json.loads((workdir / SUMMARY_FILE).read_text())
    made = make_folder(workdir, "workdir", "--workdir")
    lock = FolderLock(workdir, "workdir")
    unlocked_before = not lock.path.exists()
    with lock:
        try:
            finished = check_workdir(workdir, profile)
        except OrchardNavError:  # refused (changed since the check above): leave it as found
            if unlocked_before:
                lock.path.unlink(missing_ok=True)
            for folder in reversed(made):
                with contextlib.suppress(OSError):
                    folder.rmdir()
            raise
        if finished:  # another process finished it meanwhile
            return json.loads((workdir / SUMMARY_FILE).read_text())
        return _run_dagger(workdir, profile, workers, progress, stop_after, flier)


def _run_dagger(
    workdir: Path, profile: DaggerProfile, workers: Workers, progress: bool, stop_after: int | None,
    flier: Flier | None = None,
) -> dict[str, Any]:
    """`run_dagger` once the workdir is locked and checked."""
    policy: Path | None = None
    last = profile.iterations if stop_after is None else min(stop_after, profile.iterations)
    bar = progress_bar(range(last + 1), desc="iterations", disable=not progress)
    for k in bar:
        policy = run_iteration(workdir, profile, k, policy, workers, progress, flier)
        rate = json.loads((iteration_dir(workdir, k) / "metrics.json").read_text()).get(
            "rollouts", {}).get("intervention_rate")
        if rate is not None:
            bar.set_postfix(intervention_rate=f"{rate:.3f}")
        log.info("iteration %d done%s", k, f": intervention rate {rate:.3f}" if rate is not None else "")
    if last < profile.iterations:
        return summarize(workdir)
    if profile.eval_flights_per_row:
        here = iteration_dir(workdir, FINAL)
        if not (here / "metrics.json").exists():
            results = roll_out(profile, FINAL, workdir, policy, workers, progress, flier)
            draw_maps(results, here / "maps")
            doc = iteration_metrics(results)
            doc["iteration"] = FINAL
            doc["controller_flown"] = stored_path(policy, workdir)
            write_json(here / "metrics.json", doc)
    summary = summarize(workdir)
    draw_plots(workdir)
    write_json(workdir / SUMMARY_FILE, summary)
    return summary


def run_iteration(
    workdir: Path, profile: DaggerProfile, k: int, policy: Path | None, workers: Workers, progress: bool,
    flier: Flier | None = None,
) -> Path:
    """Iteration ``k`` in a locked, checked workdir (each step skipped when its marker file
    exists): fly with ``policy`` (None at iteration 0), label, aggregate, fit, and with
    ``eval_flights`` evaluate the fitted policy. Returns the policy fitted at ``k``."""
    here = iteration_dir(workdir, k)
    metrics_path = here / "metrics.json"
    if not metrics_path.exists():
        results = roll_out(profile, k, workdir, policy, workers, progress, flier)
        counts = label(profile, results)
        draw_maps(results, here / "maps")
        agg = here / "aggregate.json"
        if not agg.exists():
            write_json(agg, {"episodes": aggregate(workdir, results), **counts})
        if not (here / "fit.json").exists():
            run = fit(profile, k, workdir)
            write_json(here / "fit.json", {"policy": stored_path(run, workdir)})
        doc = iteration_metrics(results, counts)
        doc["iteration"] = k
        doc["controller_flown"] = stored_path(policy, workdir) if policy else None
        doc["policy_fitted"] = stored_path(here / "policy", workdir)
        write_json(metrics_path, doc)
    fitted = resolved_path(json.loads((here / "fit.json").read_text())["policy"], workdir)
    if profile.eval_flights and not (here / EVAL_DIR / "metrics.json").exists():
        results = evaluate_policy(profile, k, workdir, fitted, workers, progress, flier)
        draw_maps(results, here / EVAL_DIR / "maps")
        write_json(here / EVAL_DIR / "metrics.json", {"iteration": k, "policy": stored_path(fitted, workdir),
                                                       **eval_metrics(results, profile.rows)})
    for name in profile.eval_reference if k == 0 else ():
        there = reference_dir(workdir, name)
        if profile.eval_flights and not (there / "metrics.json").exists():
            results = evaluate_reference(profile, name, there, workers, progress, flier)
            write_json(there / "metrics.json", {"controller": name, **eval_metrics(results, profile.rows)})
    return fitted


def summarize(workdir: str | Path) -> dict[str, Any]:
    """Per iteration: intervention rate (pooled and per flight), interventions/100 m, distance
    between failures, demonstrations added, and with ``eval_flights`` the fitted policy's
    evaluation (watched rate, distance alone); read from the iterations' metrics JSON."""
    workdir = Path(workdir)
    profile = load_yaml(DaggerProfile, workdir / PROFILE_FILE)
    rows = []
    for name in [f"iter_{k}" for k in range(profile.iterations + 1)] + [FINAL]:
        path = workdir / name / "metrics.json"
        if not path.exists():
            continue
        doc = json.loads(path.read_text())
        r = doc.get("rollouts", {})
        rows.append({
            "iteration": doc["iteration"],
            "flights": len(doc["flights"]),
            "intervention_rate": r.get("intervention_rate"),
            "intervention_rates": r.get("intervention_rates"),
            "interventions_per_100m": r.get("interventions_per_100m"),
            "mean_distance_between_failures_m": r.get("mean_distance_between_failures_m"),
            "collisions": r.get("collisions", sum(f["outcome"] == "collision" for f in doc["flights"])),
            "demonstrations_added": doc.get("labels", {}).get("demonstrations"),
            "frames_added": doc.get("labels", {}).get("frames"),
            "policy": doc.get("policy_fitted"),
            **_eval_summary(workdir / name / EVAL_DIR / "metrics.json"),
        })
    references = {name: _eval_summary(reference_dir(workdir, name) / "metrics.json")
                  for name in profile.eval_reference}
    return {"profile": profile.name, "controller": profile.controller,
            "iterations": rows, "references": references}


def _eval_summary(path: Path) -> dict[str, Any]:
    """The summary's entries for a policy's evaluation flights (None where there were none):
    the watched rate (pooled, per flight, and over the training rows and the unseen rows when
    the flights fly both) and the distance alone."""
    doc = json.loads(path.read_text()) if path.exists() else {}
    watched, alone = doc.get("watched", {}), doc.get("alone", {})
    return {"eval_intervention_rate": watched.get("intervention_rate"),
            "eval_intervention_rates": watched.get("intervention_rates"),
            "eval_rate_training_rows": doc.get("watched_training_rows", {}).get("intervention_rate"),
            "eval_rate_unseen_rows": doc.get("watched_unseen_rows", {}).get("intervention_rate"),
            "alone_distance_m": alone.get("distance_m_mean"),
            "alone_distances_m": alone.get("distances_m"),
            "alone_completed": alone.get("completed")}


def metrics_paths(workdir: Path) -> list[Path]:
    """The iterations' ``metrics.json`` in order, the final evaluation's last."""
    paths = sorted(workdir.glob("iter_*/metrics.json"), key=lambda p: int(p.parent.name[5:]))
    return paths + list(workdir.glob(f"{FINAL}/metrics.json"))


def draw_plots(workdir: Path) -> list[Path]:
    """Redraw ``intervention_rate.png`` and ``commands.png`` from the workdir's metrics JSON."""
    paths = metrics_paths(Path(workdir))
    if not paths:
        raise OrchardNavError(f"{workdir}: no iter_*/metrics.json (not an imitation-loop workdir?)")
    out = [Path(workdir) / "intervention_rate.png", Path(workdir) / "commands.png"]
    intervention_boxplot(paths, out[0])
    command_histograms(paths, out[1])
    return out
