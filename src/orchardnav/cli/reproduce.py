"""`orchardnav reproduce`: the paper's whole evaluation in one command (`orchardnav.report`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import typer

from orchardnav.cli.flags import ADDRESS, BACKEND, WORKERS_HELP, chosen_backend
from orchardnav.errors import OrchardNavError
from orchardnav.report.profile import ALL_CONTROLLERS, PROFILES


def reproduce(
    workdir: Path = typer.Option(..., "--workdir", help="Folder of the run; rerun on it to continue."),
    profile: str = typer.Option(
        "quick", help=f"One of {', '.join(PROFILES)}: tiny (seconds, for checks), quick (2-core CPU), "
                      "standard (the paper's VAE and rows, a long background run), paper (for a GPU)."),
    controllers: str = typer.Option(
        ",".join(ALL_CONTROLLERS), help="Comma-separated controllers, vae among them: "
                                        f"{', '.join(ALL_CONTROLLERS)}."),
    seeds: int = typer.Option(1, help="Repeat the whole pipeline with this many seeds (seed, seed + 1, …)."),
    seed: int | None = typer.Option(None, help="First seed (default: the profile's, 0)."),
    dronet_weights: str = typer.Option(
        "", help="DroNet's Keras model_weights.h5 for dronet-pretrained "
                  "(default: $ORCHARDNAV_DRONET_WEIGHTS)."),
    workers: int | None = typer.Option(None, help=WORKERS_HELP),
    backend: str = BACKEND.default,
    address: str | None = ADDRESS.default,
    pilot: str = typer.Option("default", help="The simulated pilot: default, late, inconsistent or "
                                              "fitted:DATASET (docs/dagger.md)."),
    progress: bool = typer.Option(True, help="Progress bars (on a terminal)."),
) -> None:
    """Reproduce the paper's evaluation: every controller's loop on the same flight plan, then the
    distance, unseen-orchard and speed flights, processing time, histograms, trajectories and
    failure analysis; writes WORKDIR/report.md, report.json and the figures. Resumable."""
    from orchardnav.report.markdown import headline
    from orchardnav.report.profile import get_reproduce_profile
    from orchardnav.report.run import run_reproduce

    rollouts = chosen_backend(backend, workers, address)
    names = tuple(c.strip() for c in controllers.split(",") if c.strip())
    chosen = get_reproduce_profile(profile, controllers=names, dronet_weights=dronet_weights or None)
    if seed is not None:
        chosen = dataclasses.replace(chosen, loop=dataclasses.replace(chosen.loop, seed=seed))
    if pilot != "default":
        from orchardnav.eval.pilot_fit import pilot_config

        chosen = dataclasses.replace(chosen, loop=dataclasses.replace(
            chosen.loop, pilot=pilot_config(pilot, chosen.loop.pilot)))
    if seeds < 1:
        raise OrchardNavError(f"--seeds must be ≥ 1, got {seeds}")
    doc = run_reproduce(workdir, chosen, seeds=seeds, workers=rollouts, progress=progress)
    typer.echo(headline(doc))
    typer.echo(f"report: {Path(workdir).resolve() / 'report.md'} (report.json, figures beside it)")
