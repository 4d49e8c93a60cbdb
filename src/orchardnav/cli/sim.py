"""`orchardnav sim …`: fly the simulated quadrotor."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(help="Fly the simulated quadrotor.", no_args_is_help=True)


@app.command("expert")
def expert(
    out: Path = typer.Option(Path("outputs/expert"), help="Folder for frames, maps and the summary."),
    presets: str = typer.Option("mixed,walnut,almond", help="Comma-separated presets, one row each."),
    row: int = typer.Option(3, help="Flight row (0 … 7)."),
    season: str = typer.Option(None, help="Season (default: the preset's)."),
    time_of_day: str = typer.Option("noon", help="morning, noon or afternoon."),
    weather: str = typer.Option("sunny", help="sunny or cloudy."),
    seed: int = typer.Option(0, help="Seed of the orchards and the flights."),
    frames: int = typer.Option(8, help="Camera frames in each strip."),
) -> None:
    """The simulated pilot flies one row of each preset: frame strips, top-down maps, a summary."""
    from orchardnav.pilot.demo import fly_presets

    summary = fly_presets(
        out,
        [p.strip() for p in presets.split(",") if p.strip()],
        row=row,
        season=season,
        time_of_day=time_of_day,
        weather=weather,
        seed=seed,
        n_frames=frames,
    )
    for name, flight in summary["flights"].items():
        print(
            f"{name:7s} {flight['outcome']:9s} {flight['distance_m']:6.1f} m in {flight['time_s']:5.1f} s"
            f"  strip: {flight['strip']}  map: {flight['map']}"
        )
    print(f"summary: {out / 'summary.json'}")
