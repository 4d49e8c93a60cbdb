"""Intervention-based imitation learning (HG-DAgger; paper, Sec. 3.1 and Algorithm 1).

Iteration 0: the simulated pilot flies the training rows of the ``mixed`` orchard in varied
seasons, weather and times of day; every frame trains the VAE, the demonstration flights' ticks
are the initial demonstrations, and the policy is fitted on them. Iterations 1…N: the policy
flies the training rows while the pilot watches and takes over when the flight becomes unsafe;
every tick is recorded, only the pilot's join the demonstrations, and the policy is refitted
on all of them (the VAE too with ``retrain_vae``).

One iteration is four functions, each testable alone::

    results = roll_out(profile, k, workdir, controller_run)   # fly, record shards
    counts  = label(results)                                  # pilot ticks = demonstrations
    ids     = aggregate(workdir, results)                     # shards → the workdir's dataset
    run     = fit(profile, k, workdir)                        # VAE (iteration 0) + policy

`run_dagger` strings them together, resumably: each step leaves a marker file, a killed run
rerun on the same workdir skips what is done, and a finished workdir is never rewritten.

Workdir layout::

    W/profile.yaml        the profile (refused if a rerun asks for another)
    W/dataset/            the flight dataset: every iteration's episodes (tag ``flight:<key>``)
    W/iter_K/flights/     per flight: <key>.json (spec, metrics), <key>.npz (track)
    W/iter_K/aggregate.json, vae/ (iteration 0), policy/, metrics.json, maps/<key>.png
    W/final/              the last policy flown once more (evaluation, not aggregated)
    W/summary.json        written last: intervention rate per iteration; its presence = finished
    W/intervention_rate.png, W/commands.png
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.config import load_yaml, save_yaml, to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.eval.rollout import FlightResult, FlightSpec, RolloutConfig, run_flights
from orchardnav.keys import STATE_NAMES
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.vae import VAEConfig
from orchardnav.pilot.shared_control import PilotConfig
from orchardnav.sim.flight import SimConfig
from orchardnav.train.policy import PolicyTrainConfig
from orchardnav.train.trainer import TrainerConfig
from orchardnav.train.vae import VAETrainConfig

log = logging.getLogger(__name__)

PROFILE_FILE = "profile.yaml"
SUMMARY_FILE = "summary.json"
DATASET_DIR = "dataset"
VAE_ONLY_TAG = "vae-only"
"""Tag of iteration-0 pilot flights that feed the VAE but not the demonstrations."""
CONTROLLERS = ("vae", "ross2013", "dronet", "dronet-pretrained")
"""Controllers the loop can fit (``vae``: the paper's; the others: its baselines)."""


@dataclass(frozen=True)
class DaggerProfile:
    """Scale and settings of one run of the imitation loop (saved as ``profile.yaml``)."""

    name: str = "paper"
    """Profile name (for reports)."""
    controller: str = "vae"
    """What learns: ``vae`` (VAE + latent policy) or a baseline (its default config)."""
    iterations: int = 3
    """Intervention iterations after the initial demonstrations (paper: 3)."""
    preset: str = "mixed"
    """Orchard of the training rows (paper: the mixed-species orchard)."""
    rows: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    """Training rows (paper: six)."""
    orchard_seed: int = 0
    """Seed of the training orchard's layout."""
    row_length: float | None = None
    """Row length, m; None: the preset's (≈73 m)."""
    seasons: tuple[str, ...] = ("summer", "autumn", "winter")
    """Seasons the flights are drawn from (paper: summer, autumn, winter)."""
    times_of_day: tuple[str, ...] = ("morning", "noon", "afternoon")
    """Times of day drawn from."""
    weathers: tuple[str, ...] = ("sunny", "cloudy")
    """Weathers drawn from."""
    demo_flights_per_row: int = 1
    """Iteration 0: pilot flights per row whose ticks are the initial demonstrations."""
    vae_flights_per_row: int = 4
    """Iteration 0: further pilot flights per row that feed the VAE only."""
    rollout_flights_per_row: int = 1
    """Iterations ≥ 1: agent flights per row under the pilot's watch."""
    eval_flights_per_row: int = 1
    """After the last iteration: flights per row of the final policy (not aggregated); 0: none."""
    retrain_vae: bool = False
    """Refit the VAE on all frames every iteration (the paper fits it once)."""
    seed: int = 0
    """Seeds every flight and fit."""
    sim: SimConfig = field(default_factory=SimConfig)
    """The simulated drone and camera."""
    pilot: PilotConfig = field(default_factory=PilotConfig)
    """The simulated pilot."""
    vae: VAETrainConfig = field(default_factory=VAETrainConfig)
    """How the VAE is fitted."""
    policy: PolicyTrainConfig = field(default_factory=PolicyTrainConfig)
    """How the policy is fitted."""

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.iterations < 0:
            raise ValueError(f"iterations must be ≥ 0, got {self.iterations}")
        if not self.rows or min(self.rows) < 0:
            raise ValueError(f"rows must be one or more lane indices ≥ 0, got {self.rows}")
        if self.demo_flights_per_row < 1:
            raise ValueError(f"demo_flights_per_row must be ≥ 1, got {self.demo_flights_per_row}")
        for name in ("vae_flights_per_row", "eval_flights_per_row"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if self.rollout_flights_per_row < 1:
            raise ValueError(f"rollout_flights_per_row must be ≥ 1, got {self.rollout_flights_per_row}")
        if not (self.seasons and self.times_of_day and self.weathers):
            raise ValueError("seasons, times_of_day and weathers must each name at least one")
        if self.vae.model.image_size > min(self.sim.image_width, self.sim.image_height):
            raise ValueError(
                f"the VAE's image_size ({self.vae.model.image_size}) exceeds the camera image "
                f"({self.sim.image_width}×{self.sim.image_height})"
            )


# The policy sees the state without its yaw rate. In simulation the pilot's sticks are smooth,
# so the yaw rate is the last command, lagged: on the pilot's ticks it alone explains R² ≈ 0.97
# of the command (ridge regression, quick profile). A policy given it learns to keep turning the
# way it turns (the "copycat" failure of imitation from observation histories) and flies worse
# than a constant command; without it, the steering must come from the camera.
POLICY_STATE = tuple(name for name in STATE_NAMES if name != "yaw_rate")


def paper_profile() -> DaggerProfile:
    """The paper's scale: 30 pilot flights of the six 73 m rows (≈110k frames for the VAE),
    six of them the initial demonstrations (≈23k ticks), three iterations. For a GPU."""
    return DaggerProfile(
        name="paper",
        pilot=PilotConfig(),
        policy=PolicyTrainConfig(model=PolicyConfig(state_inputs=POLICY_STATE)),
    )


def quick_profile() -> DaggerProfile:
    """Scaled down for a 2-core CPU (≤ 20 min end to end): 20 m rows, a 64×64 camera and a
    small VAE (latent 128) trained for 30 epochs; the policy reads the latent mean, since the
    posterior of a briefly trained VAE is close to the prior and a sampled z is mostly noise.
    β is the paper's 3 scaled by the pixel count (64² / 128²): the reconstruction term is summed
    over pixels, so on smaller frames the paper's β weighs the KL term more and the latent
    collapses (measured at 32 px: latent-mean spread 0.19 at β = 3, 0.38 at β = 0.1875). Flown
    alone on the six training rows after the (perturbed) demonstrations, this VAE's policy
    went 15.7 m on average (a constant command: 12.9 m)."""
    trainer = TrainerConfig(epochs=30, batch_size=32, lr=1e-3, patience=0, device="cpu", progress=False)
    return DaggerProfile(
        name="quick",
        row_length=20.0,
        demo_flights_per_row=1,
        vae_flights_per_row=0,
        sim=SimConfig(image_width=64, image_height=64),
        pilot=PilotConfig(),
        vae=VAETrainConfig(
            model=VAEConfig(image_size=64, latent_dim=128, channels=(16, 32, 64, 128, 128)),
            beta=3.0 * (64 / 128) ** 2,
            trainer=trainer,
            recon_grid=8,
        ),
        policy=PolicyTrainConfig(
            model=PolicyConfig(hidden=(256, 256), latent_dim=128, state_inputs=POLICY_STATE),
            trainer=dataclasses.replace(trainer, epochs=30, batch_size=128, patience=5),
            sample_latent=False,
        ),
    )


def tiny_profile() -> DaggerProfile:
    """One short row, one iteration, tiny networks: the loop end to end in seconds (tests)."""
    trainer = TrainerConfig(epochs=1, batch_size=16, lr=1e-3, patience=0, device="cpu", progress=False,
                            val_fraction=0.0)
    return DaggerProfile(
        name="tiny",
        iterations=1,
        rows=(2,),
        row_length=6.0,
        seasons=("summer",),
        demo_flights_per_row=1,
        vae_flights_per_row=0,
        eval_flights_per_row=0,
        sim=SimConfig(image_width=32, image_height=32, max_time_s=12.0),
        pilot=PilotConfig(),
        vae=VAETrainConfig(model=VAEConfig(image_size=32, latent_dim=8, channels=(4, 8, 8, 8, 8)),
                           trainer=trainer, recon_grid=0),
        policy=PolicyTrainConfig(model=PolicyConfig(hidden=(16, 16)), trainer=trainer),
    )


PROFILES = {"paper": paper_profile, "quick": quick_profile, "tiny": tiny_profile}
"""Named profiles (factories)."""


def get_profile(name: str, **overrides: Any) -> DaggerProfile:
    """Profile ``name`` with top-level fields replaced (``iterations=…``, ``controller=…``)."""
    if name not in PROFILES:
        raise OrchardNavError(f"unknown profile {name!r}; expected one of {sorted(PROFILES)}")
    try:
        return dataclasses.replace(PROFILES[name](), **{k: v for k, v in overrides.items() if v is not None})
    except (TypeError, ValueError) as exc:
        raise OrchardNavError(f"profile {name!r}: {exc}") from exc


# -- the four steps --------------------------------------------------------------------------------


def iteration_dir(workdir: Path, iteration: int | str) -> Path:
    """``W/iter_K`` (or ``W/final``)."""
    return Path(workdir) / (iteration if isinstance(iteration, str) else f"iter_{iteration}")


def flight_specs(
    profile: DaggerProfile, iteration: int | str, controller_run: Path | None
) -> list[FlightSpec]:
    """The flights of one iteration: the pilot's (iteration 0) or the agent's under watch.

    Conditions (season, time of day, weather) vary across flights as in the paper, by
    `condition_plan`: seasons in turn, the other two shuffled. The agent's flights take their
    conditions and seed from (profile seed, row, flight of the row) alone: every iteration,
    and the final evaluation, flies the same rows under the same conditions, gusts and pilot,
    so that what changes from one iteration to the next is the policy. (Drawn afresh each
    iteration, the conditions swamped the trend: winter flights, with bare trees, had 3-5x
    the rate of the others.)
    """
    final = iteration == "final"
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
    conditions = condition_plan(profile, len(plan), [profile.seed, 0 if demonstrating else 7])
    specs, counts = [], {}
    for i, (row, mode, tags) in enumerate(plan):
        j = counts[row] = counts.get(row, -1) + 1
        key = f"{'final' if final else f'it{it}'}-r{row}-{j}{'-vae' if tags == (VAE_ONLY_TAG,) else ''}"
        if demonstrating:
            (season, tod, weather), seed = conditions[i], profile.seed * 1_000_003 + i
        else:  # the same flight every iteration
            season, tod, weather = conditions[j * len(profile.rows) + profile.rows.index(row)]
            seed = profile.seed * 1_000_003 + 500_000 + row * 1_009 + j
        specs.append(FlightSpec(
            key=key, mode=mode, controller=None if mode == "demonstrate" else str(controller_run),
            controller_name=profile.controller, preset=profile.preset, row=row,
            season=season, time_of_day=tod, weather=weather, orchard_seed=profile.orchard_seed,
            row_length=profile.row_length, speed=profile.sim.speed, seed=seed,
            iteration=min(it, profile.iterations + 1), tags=tags,
        ))
    return specs


def condition_plan(profile: DaggerProfile, n: int, seed: list[int]) -> list[tuple[str, str, str]]:
    """``n`` (season, time of day, weather) triples: the seasons in turn, and within each season
    its (time, weather) pairs in a shuffled order, so no pair repeats until all are used."""
    rng = np.random.default_rng(seed)
    pairs = [(t, w) for t in profile.times_of_day for w in profile.weathers]
    order = {s: rng.permutation(len(pairs)) for s in profile.seasons}
    out = []
    for k in range(n):
        season = profile.seasons[k % len(profile.seasons)]
        out.append((season, *pairs[order[season][(k // len(profile.seasons)) % len(pairs)]]))
    return out


def rollout_config(profile: DaggerProfile, record: bool = True) -> RolloutConfig:
    """How the loop flies."""
    return RolloutConfig(sim=profile.sim, pilot=profile.pilot, record=record)


def roll_out(
    profile: DaggerProfile,
    iteration: int | str,
    workdir: str | Path,
    controller_run: Path | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> list[FlightResult]:
    """Fly one iteration's flights (resuming finished ones) into ``W/iter_K/``.

    Iteration 0 is the pilot's; later iterations (and ``"final"``) fly ``controller_run``.
    """
    if iteration != 0 and controller_run is None:
        raise OrchardNavError(f"iteration {iteration}: the agent's roll-outs need a controller run")
    specs = flight_specs(profile, iteration, controller_run)
    record = iteration != "final"
    return run_flights(specs, rollout_config(profile, record), iteration_dir(Path(workdir), iteration),
                       workers=workers, progress=progress, desc=f"iteration {iteration} flights")


def label(results: list[FlightResult]) -> dict[str, int]:
    """Which ticks become demonstrations: the pilot's (Algorithm 1, line "aggregate D_pilot").

    The recorder already marks each tick ``pilot`` or ``agent``; this counts them.
    ``vae-only`` flights give frames but no demonstrations.
    """
    frames = sum(len(r.pilot) for r in results)
    demos = sum(int(r.pilot.sum()) for r in results if VAE_ONLY_TAG not in r.spec.tags)
    return {"frames": frames, "demonstrations": demos, "agent_ticks": frames - sum(int(r.pilot.sum())
                                                                                   for r in results)}


def aggregate(workdir: str | Path, results: list[FlightResult]) -> list[int]:
    """Add each flight's shard to ``W/dataset`` once (idempotent) and return their episode ids.

    An episode carries the tag ``flight:<key>``; a flight already in the dataset (an
    interrupted earlier call) is not added again. Shards are deleted once all are in.
    """
    from orchardnav.data.reader import FlightDataset
    from orchardnav.data.recorder import Recorder
    from orchardnav.data.staging import add_episodes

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


def _train(out: Path, start) -> Path:
    """Run ``start(resume)`` into ``out``: resume a killed run, restart one killed before its first
    checkpoint, skip a finished one (the caller's marker says so)."""
    from orchardnav.models.checkpoint import CONFIG_FILE, RESUME_FILE

    if (out / RESUME_FILE).is_file():
        return start(True)
    if (out / CONFIG_FILE).exists():
        shutil.rmtree(out)  # cut before its first epoch ended: nothing worth keeping
    return start(False)


def vae_run_for(workdir: Path, iteration: int) -> Path:
    """The VAE the policy of ``iteration`` reads: the latest fitted at or before it."""
    for k in range(iteration, -1, -1):
        run = iteration_dir(workdir, k) / "vae"
        if (run / "model.safetensors").is_file():
            return run
    raise OrchardNavError(f"{workdir}: no fitted VAE at or before iteration {iteration}")


def fit(profile: DaggerProfile, iteration: int, workdir: str | Path) -> Path:
    """Fit the controller on everything aggregated up to ``iteration``; returns the policy run.

    The VAE (iteration 0, or every iteration with ``retrain_vae``) sees every frame; the policy
    sees the pilot's ticks of every iteration ≤ ``iteration`` except ``vae-only`` flights.
    """
    from orchardnav.data.reader import FlightDataset

    workdir = Path(workdir)
    ds = FlightDataset(workdir / DATASET_DIR)
    here = iteration_dir(workdir, iteration)
    frames = [e.id for e in ds.episodes if e.meta.iteration <= iteration]
    demos = [e.id for e in ds.episodes if e.meta.iteration <= iteration and VAE_ONLY_TAG not in e.meta.tags]
    if profile.controller != "vae":
        from orchardnav.train.baselines import default_config, train_baseline

        cfg = default_config(profile.controller)
        return _train(here / "policy", lambda resume: train_baseline(
            profile.controller, ds, here / "policy", cfg, max_iteration=iteration, episodes=demos,
            resume=resume and profile.controller != "ross2013"))
    from orchardnav.train.policy import train_policy
    from orchardnav.train.vae import train_vae

    vae_cfg = _seeded(profile.vae, profile.seed)
    if iteration == 0 or profile.retrain_vae:
        _train(here / "vae", lambda resume: train_vae(ds, here / "vae", vae_cfg, episodes=frames,
                                                      resume=resume))
    vae_run = vae_run_for(workdir, iteration)
    pol_cfg = _seeded(profile.policy, profile.seed + iteration)
    return _train(here / "policy", lambda resume: train_policy(
        vae_run, ds, here / "policy", pol_cfg, max_iteration=iteration, episodes=demos, resume=resume))


def _seeded(cfg: Any, seed: int) -> Any:
    return dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer, seed=seed))


# -- metrics and pictures ------------------------------------------------------------------------


def iteration_metrics(results: list[FlightResult], counts: dict[str, int] | None = None) -> dict[str, Any]:
    """An iteration's metrics JSON: pooled and per-flight (``eval.metrics``)."""
    from orchardnav.eval.metrics import command_histogram, pooled_metrics

    agent = [r for r in results if r.spec.mode != "demonstrate"]
    doc: dict[str, Any] = {
        "flights": [{"key": r.spec.key, "row": r.spec.row, "season": r.spec.season,
                     "time_of_day": r.spec.time_of_day, "weather": r.spec.weather, **r.metrics}
                    for r in results],
        "commands": command_histogram(np.concatenate([r.commands for r in results]),
                                      np.concatenate([r.pilot for r in results])),
    }
    if agent:
        doc["rollouts"] = pooled_metrics([r.metrics for r in agent])
    if counts is not None:
        doc["labels"] = counts
    return doc


def draw_maps(results: list[FlightResult], folder: Path) -> None:
    """A top-down map per flight (the pilot's segments red, the agent's cyan)."""
    from orchardnav.eval.plots import flight_map

    folder.mkdir(parents=True, exist_ok=True)
    for r in results:
        path = folder / f"{r.spec.key}.png"
        if not path.exists():
            flight_map(r, path)


def _write_json(path: Path, doc: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)


# -- orchestration ------------------------------------------------------------------------------


def check_workdir(workdir: Path, profile: DaggerProfile) -> bool:
    """Save the profile in a new workdir or check a rerun asks for the same; True if finished."""
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / PROFILE_FILE
    if path.exists():
        saved = load_yaml(DaggerProfile, path)
        if to_dict(saved) != to_dict(profile):
            a, b = to_dict(saved), to_dict(profile)
            diff = sorted(k for k in a if a[k] != b.get(k))
            raise OrchardNavError(
                f"{workdir}: holds a run of another profile (differs in {diff}); rerun with the "
                f"same settings to continue it, or pick another --workdir"
            )
    else:
        if any(workdir.iterdir()):
            raise OrchardNavError(f"{workdir}: not empty and not an imitation-loop workdir")
        save_yaml(profile, path)
    return (workdir / SUMMARY_FILE).exists()


def run_dagger(
    workdir: str | Path,
    profile: DaggerProfile,
    workers: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or continue) the imitation loop in ``workdir``; returns the summary.

    A workdir that already holds a finished run is left as it is and its summary returned.
    """
    from orchardnav.progress import progress_bar

    workdir = Path(workdir)
    if check_workdir(workdir, profile):
        log.info("%s: already finished; nothing to do", workdir)
        return json.loads((workdir / SUMMARY_FILE).read_text())
    policy: Path | None = None
    bar = progress_bar(range(profile.iterations + 1), desc="iterations", disable=not progress)
    for k in bar:
        here = iteration_dir(workdir, k)
        metrics_path = here / "metrics.json"
        if not metrics_path.exists():
            results = roll_out(profile, k, workdir, policy, workers, progress)
            counts = label(results)
            draw_maps(results, here / "maps")
            agg = here / "aggregate.json"
            if not agg.exists():
                _write_json(agg, {"episodes": aggregate(workdir, results), **counts})
            if not (here / "fit.json").exists():
                run = fit(profile, k, workdir)
                _write_json(here / "fit.json", {"policy": str(run)})
            doc = iteration_metrics(results, counts)
            doc["iteration"] = k
            doc["controller_flown"] = str(policy) if policy else None
            doc["policy_fitted"] = str(here / "policy")
            _write_json(metrics_path, doc)
        policy = Path(json.loads((here / "fit.json").read_text())["policy"])
        rate = json.loads(metrics_path.read_text()).get("rollouts", {}).get("intervention_rate")
        if rate is not None:
            bar.set_postfix(intervention_rate=f"{rate:.3f}")
        log.info("iteration %d done%s", k, f": intervention rate {rate:.3f}" if rate is not None else "")
    if profile.eval_flights_per_row:
        here = iteration_dir(workdir, "final")
        if not (here / "metrics.json").exists():
            results = roll_out(profile, "final", workdir, policy, workers, progress)
            draw_maps(results, here / "maps")
            doc = iteration_metrics(results)
            doc["iteration"] = "final"
            doc["controller_flown"] = str(policy)
            _write_json(here / "metrics.json", doc)
    summary = summarize(workdir)
    _plots(workdir)
    _write_json(workdir / SUMMARY_FILE, summary)
    return summary


def summarize(workdir: str | Path) -> dict[str, Any]:
    """Per iteration: intervention rate (pooled and per flight), interventions/100 m, distance
    between failures, demonstrations added; read from the iterations' metrics JSON."""
    workdir = Path(workdir)
    profile = load_yaml(DaggerProfile, workdir / PROFILE_FILE)
    rows = []
    for name in [f"iter_{k}" for k in range(profile.iterations + 1)] + ["final"]:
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
        })
    return {"profile": profile.name, "controller": profile.controller, "workdir": str(workdir.resolve()),
            "iterations": rows}


def _plots(workdir: Path) -> None:
    from orchardnav.eval.plots import command_histograms, intervention_boxplot

    paths = sorted(workdir.glob("iter_*/metrics.json"), key=lambda p: int(p.parent.name[5:]))
    paths += list(workdir.glob("final/metrics.json"))
    intervention_boxplot(paths, workdir / "intervention_rate.png")
    command_histograms(paths, workdir / "commands.png")
