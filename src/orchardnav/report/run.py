"""`run_reproduce`: every controller's loop, then the evaluation flights, per seed; resumable.

Per seed ``S`` (``W/seed_S/``):

1. ``demos/``: iteration 0, the pilot's demonstrations, flown once and shared: each trained
   controller's loop starts from a copy of these flights (hard links where the file system
   allows).
2. ``<controller>/``: the loop of each trained controller (an ordinary `run_dagger` workdir),
   on the same flight plan. Iteration by iteration, the controllers take their turn in a
   seeded random order (the paper randomised it; ``order.json``).
3. ``eval/<experiment>/<part>/<controller>/``: the evaluation flights of `report.plan` by the
   last policy of each loop, and ``dronet-pretrained`` (``W/dronet-pretrained/``, converted once).
4. ``latency.json`` (processing time per frame on each backend: torch or numpy, and
   onnxruntime from the exports in ``onnx/``) and ``histograms.json`` (the
   pilot's commands against each controller's predictions on its training set).
5. ``reference.json``: a controller that never steers on the same flights, with the same pilot
   watching (`report.reference`), after ``done.json``, so a seed finished before it existed
   gets it on a rerun; then, likewise, beyond the paper (`report.beyond`): ``monitor/``, a risk
   monitor fitted to the VAE loop's policies and judged on its flights, and ``vae-memory/`` with
   ``gaps/``, the VAE loop with a memory policy (from the VAE loop's iteration-0 VAE) and both
   loops' policies in rows with gaps, and ``mission/``, a row-end detector and a whole block flown with it.

``timings.json`` holds the wall-clock seconds each step took (summed over reruns).

Every step is skipped when its files exist, so a killed run rerun on the same workdir goes on;
``W/profile.yaml`` refuses a rerun with another profile. `report.document` then turns the
seeds' files into ``report.json``, ``report.md`` and the figures.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.deploy.latency import backend_latency
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers, as_backend
from orchardnav.eval.predict import dataset_predictions
from orchardnav.eval.rollout import RolloutConfig, run_flights
from orchardnav.imitation.loop import check_workdir, holds_profile, run_dagger, write_json
from orchardnav.imitation.plan import flight_specs, iteration_dir
from orchardnav.imitation.steps import DATASET_DIR, rollout_config
from orchardnav.lock import LOCK_NAME, FolderLock
from orchardnav.models.keras_dronet import WEIGHTS_ENV
from orchardnav.models.registry import load_controller
from orchardnav.paths import make_folder
from orchardnav.report.figures import prediction_histogram
from orchardnav.report.plan import section_specs, sections
from orchardnav.report.profile import PRETRAINED, ReproduceProfile
from orchardnav.train.common import RESUME_FILE, WEIGHTS_FILE
from orchardnav.train.dronet import PretrainedDroNetTrainConfig
from orchardnav.train.registry import train_baseline

log = logging.getLogger(__name__)

DEMOS_DIR = "demos"
ONNX_DIR = "onnx"
"""``W/seed_S/onnx/<controller>/fp32.onnx``: the exports the processing time is measured on."""
EVAL_DIR = "eval"
ORDER_FILE = "order.json"
LATENCY_FILE = "latency.json"
HISTOGRAMS_FILE = "histograms.json"
TIMINGS_FILE = "timings.json"
"""``W/seed_S/timings.json``: wall-clock seconds of each step of the seed, summed over reruns."""
DONE_FILE = "done.json"
"""``W/seed_S/done.json``: written last; the seed is complete."""


def seed_dir(workdir: Path, seed: int) -> Path:
    """``W/seed_S``."""
    return Path(workdir) / f"seed_{seed}"


def seeds_of(profile: ReproduceProfile, n: int) -> list[int]:
    """The ``n`` seeds of a run: the loop's seed and the ``n - 1`` after it."""
    if n < 1:
        raise OrchardNavError(f"seeds must be ≥ 1, got {n}")
    return [profile.loop.seed + i for i in range(n)]


def pretrained_weights(profile: ReproduceProfile) -> Path:
    """DroNet's Keras weights file for ``dronet-pretrained``; refuses a missing one before
    anything is flown."""
    path = profile.dronet_weights or os.environ.get(WEIGHTS_ENV, "")
    if not path:
        raise OrchardNavError(
            f"{PRETRAINED} needs DroNet's Keras model_weights.h5: --dronet-weights PATH or "
            f"${WEIGHTS_ENV}, or leave it out of --controllers")
    if not Path(path).is_file():
        raise OrchardNavError(f"{PRETRAINED}: weights file {path} does not exist")
    return Path(path)


def loop_profile(profile: ReproduceProfile, controller: str, seed: int):
    """The loop ``controller`` runs for ``seed``."""
    return dataclasses.replace(profile.loop, controller=controller, seed=seed)


def controller_runs(workdir: Path, profile: ReproduceProfile, seed: int) -> dict[str, Path]:
    """The run folder each controller flies in the evaluation: each loop's last policy, and the
    converted ``dronet-pretrained``."""
    runs = {c: iteration_dir(seed_dir(workdir, seed) / c, profile.loop.iterations) / "policy"
            for c in profile.trained}
    if PRETRAINED in profile.controllers:
        runs[PRETRAINED] = Path(workdir) / PRETRAINED
    return runs


def run_reproduce(
    workdir: str | Path,
    profile: ReproduceProfile,
    seeds: int = 1,
    workers: Workers = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or continue) the reproduction of ``profile`` for ``seeds`` seeds in ``workdir``,
    then write ``report.json``, ``report.md`` and the figures; returns the report document.
    ``workers``: roll-out processes (default: one per core), or a `Backend` (flights on Ray).

    One process writes a workdir at a time (`FolderLock`). A rerun with more seeds adds them.
    """
    from orchardnav.report.beyond import write_memory, write_mission, write_monitor
    from orchardnav.report.document import write_report
    from orchardnav.report.reference import write_reference

    workdir = Path(workdir)
    as_backend(workers)
    seed_list = seeds_of(profile, seeds)
    weights = pretrained_weights(profile) if PRETRAINED in profile.controllers else None
    if workdir.is_dir():
        holds_profile(workdir, profile, "a reproduction workdir")  # refuse before locking
    make_folder(workdir, "workdir", "--workdir")
    with FolderLock(workdir, "reproduction workdir"):
        check_workdir(workdir, profile)
        if weights is not None:
            convert_pretrained(workdir, weights)
        for seed in seed_list:
            run_seed(workdir, profile, seed, workers, progress)
            write_reference(workdir, profile, seed)
            write_monitor(workdir, seed, progress)
            write_memory(workdir, profile, seed, workers, progress)
            write_mission(workdir, profile, seed, progress)
        return write_report(workdir, profile, seed_list)


def convert_pretrained(workdir: Path, weights: Path) -> Path:
    """``W/dronet-pretrained``: DroNet's Keras weights converted (once; not trained)."""
    out = Path(workdir) / PRETRAINED
    if (out / "model.safetensors").is_file():
        return out
    if out.exists():
        shutil.rmtree(out)  # cut before it was saved
    cfg = PretrainedDroNetTrainConfig(weights=str(weights))
    return train_baseline(PRETRAINED, None, out, cfg)


def run_seed(workdir: Path, profile: ReproduceProfile, seed: int, workers: Workers,
             progress: bool) -> Path:
    """Steps 1–4 of the module's docstring for one seed; returns ``W/seed_S``."""
    here = seed_dir(workdir, seed)
    if (here / DONE_FILE).is_file():
        return here
    here.mkdir(parents=True, exist_ok=True)
    trained = profile.trained
    loops = {c: loop_profile(profile, c, seed) for c in trained}
    first = loops[trained[0]]
    with timed(here, "demonstrations"):
        demos = run_flights(flight_specs(first, 0, None), rollout_config(first), here / DEMOS_DIR,
                            workers=workers, progress=progress, desc=f"seed {seed}: demonstrations")
    order = []
    for k in range(profile.loop.iterations + 1):
        turn = [trained[i] for i in np.random.default_rng([seed, 31, k]).permutation(len(trained))]
        order.append(turn)
        for c in turn:
            if k == 0:
                share_demonstrations(here / DEMOS_DIR, here / c, loops[c], [d.spec.key for d in demos])
            log.info("seed %d, iteration %d: %s", seed, k, c)
            with timed(here, f"{c} iteration {k}"):
                run_dagger(here / c, loops[c], workers, progress, stop_after=k)
    write_json(here / ORDER_FILE, {"order": order})
    for c in trained:
        run_dagger(here / c, loops[c], workers, progress)
    runs = controller_runs(workdir, profile, seed)
    cfg = RolloutConfig(sim=profile.loop.sim, pilot=profile.loop.pilot, record=False)
    for experiment, part, flying in sections(profile):
        for c in flying:
            with timed(here, f"evaluation {experiment}"):
                run_flights(section_specs(profile, seed, experiment, part, c, runs[c]), cfg,
                            here / EVAL_DIR / experiment / part / c, workers=workers, progress=progress,
                            desc=f"seed {seed}: {experiment} {part}, {c}")
    if not (here / LATENCY_FILE).is_file():
        with timed(here, "processing time"):
            write_json(here / LATENCY_FILE, {c: measure_latency(run, profile, here / ONNX_DIR / c)
                                             for c, run in runs.items()})
    if not (here / HISTOGRAMS_FILE).is_file():
        with timed(here, "command histograms"):
            write_json(here / HISTOGRAMS_FILE, {
                c: training_set_histogram(runs[c], here / c / DATASET_DIR, profile, seed) for c in trained})
    write_json(here / DONE_FILE, {"seed": seed})
    return here


@contextmanager
def timed(here: Path, step: str) -> Iterator[None]:
    """Add the wall-clock seconds of the block to ``step`` in ``here/timings.json``, an
    interrupted block's too (Ctrl-C, an error: a resumed step adds up); a killed process's
    seconds are lost."""
    start = time.perf_counter()
    try:
        yield
    finally:
        if here.is_dir():
            _add_time(here, step, time.perf_counter() - start)


def _add_time(here: Path, step: str, seconds: float) -> None:
    path = here / TIMINGS_FILE
    timings = json.loads(path.read_text()) if path.is_file() else {}
    timings[step] = round(timings.get(step, 0.0) + seconds, 1)
    write_json(path, timings)


def share_demonstrations(demos: Path, loop_dir: Path, loop, keys: list[str]) -> None:
    """Seed a loop's ``iter_0/`` with the shared demonstration flights (their result files and
    recordings), so that its iteration 0 flies nothing; a flight already there is left alone."""
    check_workdir(loop_dir, loop)  # a new loop workdir takes its profile first
    dst = iteration_dir(loop_dir, 0)
    if (dst / "metrics.json").is_file():
        return
    (dst / "flights").mkdir(parents=True, exist_ok=True)
    for key in keys:
        if (dst / "flights" / f"{key}.json").is_file():
            continue  # there already (its recording may be in the loop's dataset by now)
        shard = dst / "shards" / key
        if shard.exists():
            shutil.rmtree(shard)
        shutil.copytree(demos / "shards" / key, shard, copy_function=_link_or_copy)
        _link_or_copy(demos / "flights" / f"{key}.npz", dst / "flights" / f"{key}.npz")
        _link_or_copy(demos / "flights" / f"{key}.json", dst / "flights" / f".{key}.json.tmp")
        os.replace(dst / "flights" / f".{key}.json.tmp", dst / "flights" / f"{key}.json")  # last


def share_vae(src_loop: Path, dst_loop: Path) -> None:
    """Seed a VAE loop's ``iter_0/vae/`` with another loop's fitted iteration-0 VAE (the same
    demonstrations and the same VAE config: the same fit, done once), so that its iteration 0
    trains only the policy and the two loops' policies read one encoder. A copy, not links: the
    loop resumes the run, and that rewrites some of its files. A VAE already there is left alone."""
    src, dst = iteration_dir(src_loop, 0) / "vae", iteration_dir(dst_loop, 0) / "vae"
    if (dst / RESUME_FILE).is_file() or (dst / WEIGHTS_FILE).is_file():
        return
    if not ((iteration_dir(src_loop, 0) / "fit.json").is_file() and (src / WEIGHTS_FILE).is_file()):
        raise OrchardNavError(f"{src}: no fitted iteration-0 VAE to share (its loop's iteration 0 "
                              f"is unfinished)")
    tmp = dst.with_name(f".{dst.name}.tmp")
    for old in (tmp, dst):
        if old.exists():
            shutil.rmtree(old)  # a copy or a fit cut before its first checkpoint
    shutil.copytree(src, tmp, ignore=shutil.ignore_patterns(LOCK_NAME))
    os.replace(tmp, dst)


def _link_or_copy(src: str | Path, dst: str | Path) -> None:
    """Hard-link ``src`` at ``dst`` (replacing it), or copy it where links don't work."""
    dst = Path(dst)
    dst.unlink(missing_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def measure_latency(run: Path, profile: ReproduceProfile, onnx_dir: Path) -> dict[str, Any]:
    """Processing time per frame of the controller in ``run`` on each backend it has
    (`orchardnav.deploy.latency.backend_latency`: torch or numpy, and onnxruntime fp32 for the
    neural ones, exported into ``onnx_dir``): a 640×480 camera frame to the command,
    preprocessing included, batch 1, one thread and two."""
    return backend_latency(run, onnx_dir, iterations=profile.latency_iterations, int8=False)


def training_set_histogram(run: Path, dataset: Path, profile: ReproduceProfile, seed: int) -> dict[str, Any]:
    """The pilot's commands on the loop's training set (its pilot ticks) against the
    controller's predictions on the same frames (paper, Fig. of command histograms)."""
    labels, predictions = dataset_predictions(load_controller(run), dataset, controlled_by="pilot",
                                              max_ticks=profile.histogram_ticks, seed=seed)
    return {**prediction_histogram(labels, predictions), "ticks": len(labels)}


def read_json(path: Path) -> Any:
    """A JSON file of the workdir; a missing one is an error naming it."""
    if not path.is_file():
        raise OrchardNavError(f"{path}: missing (has that seed's run finished?)")
    return json.loads(path.read_text())
