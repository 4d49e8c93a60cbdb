"""`orchardnav world …`: procedural orchards."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(help="Procedural orchards: make specs, draw maps.", no_args_is_help=True)


@app.command("make")
def make(
    out: Path = typer.Argument(..., help="Where to write the orchard spec (JSON)."),
    preset: str = typer.Option("mixed", help="mixed, walnut or almond."),
    season: str = typer.Option(None, help="spring, summer, autumn or winter (default: the preset's)."),
    time_of_day: str = typer.Option("noon", help="morning, noon or afternoon."),
    weather: str = typer.Option("sunny", help="sunny or cloudy."),
    seed: int = typer.Option(0, help="Seed of the layout."),
    map_png: Path = typer.Option(None, "--map", help="Also draw a top-down map to this PNG."),
) -> None:
    """Make an orchard spec from a preset, season, time of day, weather and seed."""
    from orchardnav.world import make_orchard, save_map

    spec = make_orchard(preset=preset, season=season, time_of_day=time_of_day, weather=weather, seed=seed)
    spec.save(out)
    rows = f"{spec.n_lanes} rows of {spec.row_length:.1f} m"
    print(f"{out}: {spec.preset} orchard, {len(spec.trees)} trees, {rows}")
    if map_png is not None:
        save_map(spec, map_png)
        print(f"map: {map_png}")


@app.command("map")
def draw(
    spec_json: Path = typer.Argument(..., help="An orchard spec (JSON) from `orchardnav world make`."),
    out: Path = typer.Argument(..., help="PNG to write."),
) -> None:
    """Draw a top-down map of an orchard spec."""
    from orchardnav.world import OrchardSpec, save_map

    save_map(OrchardSpec.load(spec_json), out)
    print(f"map: {out}")
