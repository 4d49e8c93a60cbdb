"""One iteration of intervention-based imitation learning as four functions (paper, Algorithm 1)::

    results = roll_out(profile, k, workdir, controller_run)   # fly, record shards
    counts  = label(results)                                  # pilot ticks = demonstrations
    ids     = aggregate(workdir, results)                     # shards → the workdir's dataset
    run     = fit(profile, k, workdir)                        # VAE (iteration 0) + policy

and, with ``eval_flights``, `evaluate_policy` flies the fitted policy on flights of its own.
Each is idempotent on its workdir, so `imitation.loop.run_dagger` can resume a killed run.
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from orchardnav.data.reader import FlightDataset
from orchardnav.data.recorder import Recorder
from orchardnav.data.staging import add_episodes
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers
from orchardnav.eval.rollout import Flier, FlightResult, RolloutConfig, run_flights
from orchardnav.imitation.plan import (
    EVAL_DIR,
    FINAL,
    eval_specs,
    flight_specs,
    iteration_dir,
    labelled,
    reference_specs,
)
from orchardnav.imitation.profile import DaggerProfile
from orchardnav.models.checkpoint import CONFIG_FILE, RESUME_FILE, WEIGHTS_FILE
from orchardnav.train import default_config, train_baseline
from orchardnav.train.policy import train_policy
from orchardnav.train.vae import train_vae

DATASET_DIR = "dataset"
"""The workdir's flight dataset: every iteration's episodes (tag ``flight:<key>``)."""


def rollout_config(profile: DaggerProfile, record: bool = True) -> RolloutConfig:
    """How the loop flies."""
    return RolloutConfig(sim=profile.sim, pilot=profile.pilot, record=record)


def roll_out(
    profile: DaggerProfile,
    iteration: int | str,
    workdir: str | Path,
    controller_run: Path | None = None,
    workers: Workers = None,
    progress: bool = True,
    flier: Flier | None = None,
) -> list[FlightResult]:
    """Fly one iteration's flights (resuming finished ones) into ``W/iter_K/``.

    Iteration 0 is the pilot's; later iterations (and ``"final"``) fly ``controller_run``.
    ``flier``: who flies them (a person, `imitation.human`); None: the simulated pilot.
    """
    if iteration != 0 and controller_run is None:
        raise OrchardNavError(f"iteration {iteration}: the agent's roll-outs need a controller run")
    specs = flight_specs(profile, iteration, controller_run)
    record = iteration != FINAL
    return run_flights(specs, rollout_config(profile, record), iteration_dir(Path(workdir), iteration),
                       workers=workers, progress=progress, desc=f"iteration {iteration} flights",
                       flier=flier)


def evaluate_policy(
    profile: DaggerProfile,
    iteration: int,
    workdir: str | Path,
    policy_run: Path,
    workers: Workers = None,
    progress: bool = True,
    flier: Flier | None = None,
) -> list[FlightResult]:
    """Fly the evaluation flights of the policy fitted at ``iteration`` (`plan.eval_specs`) into
    ``W/iter_K/eval/``, resuming finished ones; not recorded, not aggregated."""
    specs = eval_specs(profile, iteration, policy_run)
    return run_flights(specs, rollout_config(profile, record=False),
                       iteration_dir(Path(workdir), iteration) / EVAL_DIR, workers=workers,
                       progress=progress, desc=f"policy {iteration} evaluation flights", flier=flier)


def evaluate_reference(
    profile: DaggerProfile,
    name: str,
    out_dir: Path,
    workers: Workers = None,
    progress: bool = True,
    flier: Flier | None = None,
) -> list[FlightResult]:
    """Fly the reference controller ``name`` (``builtin:…``) on the watched evaluation flights
    (`plan.reference_specs`) into ``out_dir``, resuming finished ones; not recorded."""
    return run_flights(reference_specs(profile, name), rollout_config(profile, record=False), out_dir,
                       workers=workers, progress=progress, desc=f"{name} on the evaluation flights",
                       flier=flier)


def label(profile: DaggerProfile, results: list[FlightResult]) -> dict[str, int]:
    """Which ticks become demonstrations: the pilot's (Algorithm 1, line "aggregate D_pilot").

    The recorder already marks each tick ``pilot`` or ``agent``; this counts them.
    ``vae-only`` flights give frames but no demonstrations (`labelled`).
    """
    frames = sum(len(r.pilot) for r in results)
    pilot = sum(int(r.pilot.sum()) for r in results)
    demos = sum(int(r.pilot.sum()) for r in results if labelled(profile, r.spec.tags))
    return {"frames": frames, "demonstrations": demos, "agent_ticks": frames - pilot}


def aggregate(workdir: str | Path, results: list[FlightResult]) -> list[int]:
    """Add each flight's shard to ``W/dataset`` once (idempotent) and return their episode ids.

    An episode carries the tag ``flight:<key>``; a flight already in the dataset (an
    interrupted earlier call) is not added again. Shards are deleted once all are in.
    """
    root = Path(workdir) / DATASET_DIR
    if not (root / "dataset.json").exists():
        Recorder(root).close()
    have = {t: e.id for e in FlightDataset(root).episodes for t in e.meta.tags if t.startswith("flight:")}
    for r in results:
        tag = f"flight:{r.spec.key}"
        if tag in have:
            continue
        if r.shard is None or not r.shard.exists():
            raise OrchardNavError(f"flight {r.spec.key}: its recording {r.shard} is missing")
        (new,) = add_episodes(root, FlightDataset(r.shard))
        have[tag] = new
    for r in results:
        if r.shard is not None and r.shard.exists():
            shutil.rmtree(r.shard)
    for r in results:
        if r.shard is not None and r.shard.parent.is_dir() and not any(r.shard.parent.iterdir()):
            r.shard.parent.rmdir()
    return [have[f"flight:{r.spec.key}"] for r in results]


def _train(out: Path, start: Callable[[bool], Path]) -> Path:
    """Run ``start(resume)`` into ``out``: resume a killed run, restart one killed before its first
    checkpoint, skip a finished one (the caller's marker says so)."""
    if (out / RESUME_FILE).is_file():
        return start(True)
    if (out / CONFIG_FILE).exists():
        shutil.rmtree(out)  # cut before its first epoch ended: nothing worth keeping
    return start(False)


def vae_run_for(workdir: Path, iteration: int) -> Path:
    """The VAE the policy of ``iteration`` reads: the latest fitted at or before it."""
    for k in range(iteration, -1, -1):
        run = iteration_dir(workdir, k) / "vae"
        if (run / WEIGHTS_FILE).is_file():
            return run
    raise OrchardNavError(f"{workdir}: no fitted VAE at or before iteration {iteration}")


def _seeded(cfg: Any, seed: int) -> Any:
    return dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer, seed=seed))


def baseline_config(profile: DaggerProfile, iteration: int) -> Any:
    """The training config of the profile's baseline at ``iteration``: the profile's own for
    ``ross2013`` and ``dronet`` (seeded like the policy), the defaults for ``dronet-pretrained``."""
    seed = profile.seed + iteration
    if profile.controller == "ross2013":
        return dataclasses.replace(profile.ross2013, seed=seed)
    if profile.controller == "dronet":
        return _seeded(profile.dronet, seed)
    return default_config(profile.controller)


def fit(profile: DaggerProfile, iteration: int, workdir: str | Path) -> Path:
    """Fit the controller on everything aggregated up to ``iteration``; returns the policy run.

    The VAE (iteration 0, or every iteration with ``retrain_vae``; fine-tuned every iteration
    with ``finetune_vae_epochs``) sees every frame; the policy
    sees the pilot's ticks of every iteration ≤ ``iteration`` of the `labelled` flights.
    """
    workdir = Path(workdir)
    ds = FlightDataset(workdir / DATASET_DIR)
    here = iteration_dir(workdir, iteration)
    frames = [e.id for e in ds.episodes if e.meta.iteration <= iteration]
    demos = [e.id for e in ds.episodes if e.meta.iteration <= iteration and labelled(profile, e.meta.tags)]
    if profile.controller != "vae":
        cfg = baseline_config(profile, iteration)
        return _train(here / "policy", lambda resume: train_baseline(
            profile.controller, ds, here / "policy", cfg, max_iteration=iteration, episodes=demos,
            resume=resume and profile.controller != "ross2013"))
    vae_cfg = _seeded(profile.vae, profile.seed)
    if iteration == 0 or profile.retrain_vae:
        _train(here / "vae", lambda resume: train_vae(ds, here / "vae", vae_cfg, episodes=frames,
                                                      resume=resume))
    elif profile.finetune_vae_epochs:
        last = vae_run_for(workdir, iteration - 1)
        cfg = dataclasses.replace(vae_cfg, trainer=dataclasses.replace(
            vae_cfg.trainer, epochs=profile.finetune_vae_epochs, seed=profile.seed + iteration))
        _train(here / "vae", lambda resume: train_vae(ds, here / "vae", cfg, episodes=frames,
                                                      resume=resume, init_from=last))
    vae_run = vae_run_for(workdir, iteration)
    pol_cfg = _seeded(profile.policy, profile.seed + iteration)
    return _train(here / "policy", lambda resume: train_policy(
        vae_run, ds, here / "policy", pol_cfg, max_iteration=iteration, episodes=demos, resume=resume))
