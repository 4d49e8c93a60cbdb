"""`orchardnav dagger`: the intervention-based imitation loop, and `orchardnav demo` built on it.

A profile (``--profile``) sets the scale; its top-level settings and the shared flight
conditions are flags generated from `imitation.DaggerProfile` (``--iterations``, ``--seed``,
``--controller``, ``--speed``, …), so a flag and a profile key never disagree.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import (
    ADDRESS,
    BACKEND,
    WORKERS_HELP,
    FlagStyle,
    build_config,
    chosen_backend,
    command_with_flags,
    param,
)
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers
from orchardnav.imitation.profile import PROFILES, DaggerProfile
from orchardnav.models.registry import CONTROLLERS

PROFILE_STYLE = FlagStyle(
    unprefixed=("conditions",),
    only=("controller", "iterations", "conditions", "demo_flights_per_row", "vae_flights_per_row",
          "rollout_flights_per_row", "eval_flights_per_row", "eval_flights", "retrain_vae",
          "finetune_vae_epochs", "replay_flights", "label_vae_flights", "seed"),
    hidden=frozenset({("conditions", k) for k in ("row", "season", "time_of_day", "weather")}),
)
"""The loop's scale and seed, and what every flight shares (orchard, row length, speed, height);
rows, seasons, light and weather are the profile's plan."""


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def _table(summary: dict) -> str:
    """The loop's summary as text: the training flights' rates per iteration, and each fitted
    policy's evaluation flights (all, training rows, unseen rows; distance alone), then the
    reference controllers' rate on the same evaluation flights."""
    evaluated = any(r.get("eval_intervention_rate") is not None for r in summary["iterations"])
    split = any(r.get("eval_rate_unseen_rows") is not None for r in summary["iterations"])
    lines = [f"{'iteration':>9}  {'flights':>7}  {'interv. rate':>12}  {'per 100 m':>9}  "
             f"{'m between failures':>18}  {'collisions':>10}  {'demos added':>11}"
             + (f"  {'eval: watched rate':>18}" if evaluated else "")
             + (f"  {'train rows':>10}  {'unseen rows':>11}" if split else "")
             + (f"  {'alone m':>7}" if evaluated else "")]
    for r in summary["iterations"]:
        rate = "-" if r["intervention_rate"] is None else f"{100 * r['intervention_rate']:.1f} %"
        per = "-" if r["interventions_per_100m"] is None else f"{r['interventions_per_100m']:.2f}"
        mdbf = "-" if r["mean_distance_between_failures_m"] is None else (
            f"{r['mean_distance_between_failures_m']:.1f}")
        demos = "-" if r["demonstrations_added"] is None else str(r["demonstrations_added"])
        line = (f"{r['iteration']!s:>9}  {r['flights']:>7}  {rate:>12}  {per:>9}  {mdbf:>18}  "
                f"{r['collisions']:>10}  {demos:>11}")
        if evaluated:
            line += f"  {_pct(r.get('eval_intervention_rate')):>18}"
        if split:
            train, unseen = _pct(r.get("eval_rate_training_rows")), _pct(r.get("eval_rate_unseen_rows"))
            line += f"  {train:>10}  {unseen:>11}"
        if evaluated:
            alone = "-" if r.get("alone_distance_m") is None else f"{r['alone_distance_m']:.1f}"
            line += f"  {alone:>7}"
        lines.append(line)
    lines.append("interv. rate: the agent's training flights of that iteration, flown by the policy "
                 "fitted before it (new flights each iteration unless replay_flights)")
    if evaluated:
        lines.append("eval: the policy fitted at that iteration, on the run's evaluation flights, which "
                     "no policy trains on (watched, and alone)")
    for name, ref in summary.get("references", {}).items():
        if ref.get("eval_intervention_rate") is not None:
            where = (f" (train rows {_pct(ref['eval_rate_training_rows'])}, unseen rows "
                     f"{_pct(ref['eval_rate_unseen_rows'])})" if ref.get("eval_rate_unseen_rows") is not None
                     else "")
            lines.append(f"{name} on the same evaluation flights, watched: "
                         f"{_pct(ref['eval_intervention_rate'])}{where}")
    return "\n".join(lines)


def run(workdir: Path, profile: DaggerProfile, workers: Workers, progress: bool) -> None:
    """Run (or continue) the loop (``workers``: processes, or a `Backend`) and print its table."""
    from orchardnav.imitation.loop import run_dagger

    summary = run_dagger(workdir, profile, workers=workers, progress=progress)
    typer.echo(_table(summary))
    typer.echo(f"results: {Path(workdir).resolve()} (summary.json, intervention_rate.png, iter_*/maps/)")


def chosen_profile(kw: dict[str, Any], values: dict[str, Any], style: FlagStyle) -> DaggerProfile:
    """The named profile, its camera side and the paper's policy fitting if asked, then the
    flags given."""
    from orchardnav.imitation.profile import (
        get_profile,
        paper_policy,
        with_camera,
        with_memory,
        with_schedule,
    )

    base = get_profile(kw["profile"])
    if kw.get("pilot", "default") != "default" and not kw["pilot"].startswith("human"):
        from orchardnav.eval.pilot_fit import pilot_config

        base = dataclasses.replace(base, pilot=pilot_config(kw["pilot"], base.pilot))
    if kw["camera"] is not None:
        base = with_camera(base, kw["camera"])
    if kw["paper_policy"]:
        base = paper_policy(base)
    if kw.get("schedule") is not None:
        base = with_schedule(base, kw["schedule"])
    if kw.get("memory") is not None or kw.get("memory_stride") is not None:
        base = with_memory(base, kw.get("memory") or base.policy.model.history, kw.get("memory_stride"))
    profile = build_config(DaggerProfile, None, values, base, style)
    if profile.policy.model.history > 1 and profile.controller != "vae":
        raise OrchardNavError(f"--memory is the VAE policy's; controller {profile.controller!r} has none")
    return profile


def _dagger(kw: dict[str, Any], values: dict[str, Any]) -> None:
    from orchardnav.imitation.human import check_pilot

    backend = chosen_backend(kw["backend"], kw["workers"], kw["address"])
    profile = chosen_profile(kw, values, PROFILE_STYLE)
    if kw["pilot"].startswith("human"):
        if backend.kind != "local":
            raise OrchardNavError(f"--pilot {kw['pilot']}: a person flies here, in a window; "
                                  f"leave out --backend {backend.kind}")
        run_with_person(kw["workdir"], profile, kw["pilot"], kw["progress"])
        return
    check_pilot(kw["workdir"], "simulated")
    run(kw["workdir"], profile, backend, kw["progress"])


def run_with_person(workdir: Path, profile: DaggerProfile, pilot: str, progress: bool) -> None:
    """The loop with a person at the sticks, in the window (`imitation.human`); Esc ends the sitting."""
    from orchardnav.imitation.human import HUMAN_KINDS, ROWS_FILE, PersonFlier, SittingEnded, check_pilot
    from orchardnav.imitation.loop import run_dagger
    from orchardnav.teleop.session import make_reader
    from orchardnav.teleop.window import Window

    kind = pilot.partition(":")[2] or "keyboard"
    if pilot not in ("human", *(f"human:{k}" for k in HUMAN_KINDS)):
        raise OrchardNavError(f"--pilot {pilot!r}: a person is human (keyboard) or human:gamepad")
    check_pilot(workdir, f"human:{kind}")
    window = Window(f"orchardnav dagger: {Path(workdir).name}")
    reader = None
    try:
        reader = make_reader(kind, profile.sim.ctrl_dt)
        flier = PersonFlier(window, reader, log=typer.echo, rows_file=Path(workdir) / ROWS_FILE)
        try:
            summary = run_dagger(workdir, profile, workers=1, progress=progress, flier=flier)
        except SittingEnded as cut:
            typer.echo(f"sitting ended during flight {cut}: it is flown again next time; "
                       f"rerun the same command to go on")
            return
    finally:
        if reader is not None:
            reader.close()
        window.close()
    typer.echo(_table(summary))
    typer.echo(f"results: {Path(workdir).resolve()} (summary.json, {ROWS_FILE}: the take-overs per row)")


_WORKERS = param("workers", int | None, typer.Option(None, help=WORKERS_HELP))
CAMERA = param("camera", int | None, typer.Option(
    None, "--camera", help="Camera and VAE input side, px, a multiple of 32 (β scaled by the pixel "
                           "count); default: the profile's (quick: 96; 64 before docs/learning.md)."))
PILOT = param("pilot", str, typer.Option(
    "default", help="The simulated pilot: default, late (reacts 0.9 s after a danger, not 0.35 s), "
                    "inconsistent (thresholds drift over a sitting) or fitted:DATASET (fitted to a "
                    "person's recorded sitting); or a person in a window: human (keyboard) or "
                    "human:gamepad (dagger only); docs/dagger.md, docs/teleop.md."))
PAPER_POLICY = param("paper_policy", bool, typer.Option(
    False, "--paper-policy", help="Fit the policy as the paper: one MLP, early stopping on held-out "
                                  "episodes (the quick profile fits five on every episode; "
                                  "docs/learning.md)."))
SCHEDULE = param("schedule", str | None, typer.Option(
    None, "--schedule", help="Seasons of the flights: paper (demonstrations in summer and autumn, "
                             "iterations in autumn and winter, evaluation in all) or all (every "
                             "flight in any season); default: the profile's (quick, paper: paper)."))
MEMORY = param("memory", int | None, typer.Option(
    None, "--memory", help="Latents the VAE policy reads: this tick's and N-1 earlier ones "
                           "(PolicyConfig.history; default: the profile's, 1, no memory; "
                           "docs/memory.md)."))
MEMORY_STRIDE = param("memory_stride", int | None, typer.Option(
    None, "--memory-stride", help="Ticks between the remembered latents (default 15: 0.5 s at 30 Hz)."))

dagger = command_with_flags(
    DaggerProfile,
    [
        param("workdir", Path,
              typer.Option(..., "--workdir", help="Folder of the run; rerun on it to continue.")),
        param("profile", str, typer.Option(
            "quick", help=f"One of {', '.join(PROFILES)}: quick (2-core CPU, about 22 min), paper (the "
                          "paper's scale, for a GPU machine), tiny (seconds, for checks).")),
        _WORKERS,
        BACKEND,
        ADDRESS,
        CAMERA,
        PAPER_POLICY,
        SCHEDULE,
        MEMORY,
        MEMORY_STRIDE,
        PILOT,
        param("progress", bool, typer.Option(True, help="Progress bars (on a terminal).")),
    ],
    _dagger,
    "Run HG-DAgger: pilot demonstrations, then N iterations of agent flights under the pilot's "
    f"watch; writes datasets, checkpoints, metrics JSON and maps per iteration into WORKDIR. "
    f"Controllers: {', '.join(CONTROLLERS)}.",
    PROFILE_STYLE,
)


def demo(
    workdir: Path = typer.Option(Path("runs/demo"), "--workdir", help="Where the demo run goes."),
    workers: int | None = typer.Option(None, help="Roll-out processes (default: the number of cores)."),
) -> None:
    """The imitation loop at the quick profile; prints the intervention rate per iteration, then
    the command that reproduces the paper's whole evaluation (too long for a demo)."""
    from orchardnav.imitation.profile import get_profile

    run(workdir, get_profile("quick"), workers, progress=True)
    typer.echo(REPRODUCE_HINT)


REPRODUCE_HINT = (
    "The paper's whole evaluation (every controller's loop, distances, unseen orchards, speeds, "
    "t-tests, processing time): orchardnav reproduce --workdir runs/reproduce --profile quick "
    "(docs/reproduce.md)")
"""What `demo` prints last: the quick report takes longer than a demo should (docs/reproduce.md)."""
