"""`orchardnav eval …`: fly a trained controller and measure it; plots and t-tests from saved JSON."""

from __future__ import annotations

import json
from pathlib import Path

import typer

app = typer.Typer(help="Evaluate controllers: flights, metrics, plots, t-tests.", no_args_is_help=True)


def _ints(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise typer.BadParameter(f"expected comma-separated integers, got {text!r}") from exc


@app.command()
def fly(
    controller: Path = typer.Option(..., "--controller", help="Run folder of a trained controller."),
    out: Path = typer.Option(..., "--out", help="Folder for flights/, maps/ and metrics.json."),
    preset: str = typer.Option("mixed", help="Orchard preset: mixed, walnut, almond."),
    rows: str = typer.Option("6,7", help="Comma-separated rows (mixed: 0-5 train, 6-7 unseen)."),
    flights: int = typer.Option(1, help="Flights per row."),
    watch: bool = typer.Option(True, help="The pilot watches and takes over (else: nobody watching)."),
    season: str | None = typer.Option(None, help="Season (default: the preset's)."),
    time_of_day: str = typer.Option("noon", help="morning, noon or afternoon."),
    weather: str = typer.Option("sunny", help="sunny or cloudy."),
    row_length: float | None = typer.Option(None, help="Row length, m (default: the preset's)."),
    speed: float = typer.Option(0.6, help="Forward speed, m/s."),
    image_size: int = typer.Option(128, help="Camera image side, px."),
    orchard_seed: int = typer.Option(0, help="Seed of the orchard layout."),
    seed: int = typer.Option(0, help="Seeds the flights."),
    workers: int | None = typer.Option(None, help="Processes (default: the number of cores)."),
) -> None:
    """Fly CONTROLLER along rows and write per-flight and pooled metrics and a map per flight."""
    from orchardnav.eval.evaluate import evaluate

    doc = evaluate(controller, out, preset=preset, rows=_ints(rows), flights_per_row=flights,
                   watch=watch, season=season, time_of_day=time_of_day, weather=weather,
                   row_length=row_length, speed=speed, image_size=image_size,
                   orchard_seed=orchard_seed, seed=seed, workers=workers)
    typer.echo(json.dumps(doc["rollouts"], indent=1))
    typer.echo(f"results: {out.resolve()}")


@app.command()
def plots(workdir: Path = typer.Argument(..., help="A dagger workdir.")) -> None:
    """Redraw a dagger workdir's intervention-rate box plot and command histograms from its JSON."""
    from orchardnav.eval.plots import command_histograms, intervention_boxplot

    paths = sorted(workdir.glob("iter_*/metrics.json"), key=lambda p: int(p.parent.name[5:]))
    paths += list(workdir.glob("final/metrics.json"))
    if not paths:
        raise typer.BadParameter(f"{workdir}: no iter_*/metrics.json")
    intervention_boxplot(paths, workdir / "intervention_rate.png")
    command_histograms(paths, workdir / "commands.png")
    typer.echo(f"{workdir / 'intervention_rate.png'}\n{workdir / 'commands.png'}")


@app.command()
def ttest(
    a: Path = typer.Argument(..., help="metrics.json of controller A (or an iteration)."),
    b: Path = typer.Argument(..., help="metrics.json of controller B."),
) -> None:
    """Welch's t-test on the per-flight intervention rates of two metrics files."""
    from orchardnav.eval.metrics import welch_ttest

    ra = json.loads(a.read_text())["rollouts"]["intervention_rates"]
    rb = json.loads(b.read_text())["rollouts"]["intervention_rates"]
    typer.echo(json.dumps(welch_ttest(ra, rb)))
