"""`orchardnav world …`: procedural orchards. ``world make``'s flags come from `world.OrchardOptions`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import build_config, command_with_flags, param
from orchardnav.world.generate import OrchardOptions

app = typer.Typer(help="Procedural orchards: make specs, draw maps.", no_args_is_help=True)


def _make(kw: dict[str, Any], values: dict[str, Any]) -> None:
    from orchardnav.world import make_orchard, save_map

    out, map_png = kw["out"], kw["map_png"]
    spec = make_orchard(build_config(OrchardOptions, None, values))
    spec.save(out)
    rows = f"{spec.n_lanes} rows of {spec.row_length:.1f} m"
    typer.echo(f"{out}: {spec.preset} orchard, {len(spec.trees)} trees, {rows}")
    if map_png is not None:
        save_map(spec, map_png)
        typer.echo(f"map: {map_png}")


app.command("make")(command_with_flags(
    OrchardOptions,
    [
        param("out", Path, typer.Argument(..., help="Where to write the orchard spec (JSON).")),
        param("map_png", Path | None,
              typer.Option(None, "--map", help="Also draw a top-down map to this PNG.")),
    ],
    _make,
    "Make an orchard spec from a preset, season, time of day, weather and seed.",
))


@app.command("map")
def draw(
    spec_json: Path = typer.Argument(..., help="An orchard spec (JSON) from `orchardnav world make`."),
    out: Path = typer.Argument(..., help="PNG to write."),
) -> None:
    """Draw a top-down map of an orchard spec."""
    from orchardnav.world import OrchardSpec, save_map

    save_map(OrchardSpec.load(spec_json), out)
    typer.echo(f"map: {out}")
