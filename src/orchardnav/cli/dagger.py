"""`orchardnav dagger`: the intervention-based imitation loop, and the demo built on it."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def _table(summary: dict) -> str:
    lines = [f"{'iteration':>9}  {'flights':>7}  {'interv. rate':>12}  {'per 100 m':>9}  "
             f"{'m between failures':>18}  {'collisions':>10}  {'demos added':>11}"]
    for r in summary["iterations"]:
        rate = "-" if r["intervention_rate"] is None else f"{100 * r['intervention_rate']:.1f} %"
        per = "-" if r["interventions_per_100m"] is None else f"{r['interventions_per_100m']:.2f}"
        mdbf = "-" if r["mean_distance_between_failures_m"] is None else (
            f"{r['mean_distance_between_failures_m']:.1f}")
        demos = "-" if r["demonstrations_added"] is None else str(r["demonstrations_added"])
        lines.append(f"{r['iteration']!s:>9}  {r['flights']:>7}  {rate:>12}  {per:>9}  {mdbf:>18}  "
                     f"{r['collisions']:>10}  {demos:>11}")
    return "\n".join(lines)


def dagger(
    workdir: Path = typer.Option(..., "--workdir", help="Folder of the run; rerun on it to continue."),
    controller: str = typer.Option("vae", help="What learns: vae, ross2013, dronet, dronet-pretrained."),
    iterations: int | None = typer.Option(None, help="Intervention iterations (profile's default: 3)."),
    profile: str = typer.Option("quick", help="quick (2-core CPU, ≤ 20 min), paper (the paper's scale, "
                                              "for a GPU machine) or tiny (seconds, for checks)."),
    workers: int | None = typer.Option(None, help="Roll-out processes (default: the number of cores)."),
    progress: bool = typer.Option(True, help="Show progress bars."),
) -> None:
    """Run HG-DAgger: pilot demonstrations, then N iterations of agent flights under the pilot's
    watch; writes datasets, checkpoints, metrics JSON and maps per iteration into WORKDIR."""
    from orchardnav.train.dagger import get_profile, run_dagger

    prof = get_profile(profile, controller=controller, iterations=iterations)
    summary = run_dagger(workdir, prof, workers=workers, progress=progress)
    typer.echo(_table(summary))
    typer.echo(f"results: {Path(workdir).resolve()} (summary.json, intervention_rate.png, iter_*/maps/)")


def demo(
    workdir: Path = typer.Option(Path("runs/demo"), "--workdir", help="Where the demo run goes."),
    workers: int | None = typer.Option(None, help="Roll-out processes (default: the number of cores)."),
) -> None:
    """The imitation loop at the quick profile; prints the intervention rate per iteration."""
    dagger(workdir=workdir, controller="vae", iterations=None, profile="quick", workers=workers,
           progress=True)


def summary(workdir: Path = typer.Argument(..., help="A dagger workdir.")) -> None:
    """Print a dagger workdir's summary (JSON)."""
    from orchardnav.train.dagger import summarize

    typer.echo(json.dumps(summarize(workdir), indent=1))
