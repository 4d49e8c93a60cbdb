"""`orchardnav world …`: procedural orchards. ``world make``'s flags come from `world.OrchardOptions`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import build_config, command_with_flags, param
from orchardnav.errors import OrchardNavError
from orchardnav.world.generate import OrchardOptions
from orchardnav.world.spec import OrchardSpec

app = typer.Typer(help="Procedural orchards: make specs, draw maps.", no_args_is_help=True)

FORCE = typer.Option(False, "--force", help="Overwrite an existing output file.")


def check_output_file(path: Path, force: bool, suffixes: tuple[str, ...] = ()) -> None:
    """Refuse an output path that is a folder, sits in no folder, or (without ``force``) exists.

    Called before any work, so that a refused command writes nothing.
    """
    if path.is_dir():
        raise OrchardNavError(f"{path}: is a directory; give the path of the file to write")
    if suffixes and path.suffix.lower() not in suffixes:
        raise OrchardNavError(f"{path}: expected a file name ending in {' or '.join(suffixes)}")
    if not path.parent.is_dir():
        raise OrchardNavError(f"{path.parent}: no such directory")
    if path.exists() and not force:
        raise OrchardNavError(f"{path}: already exists; pass --force to overwrite it")


def gap_line(spec: OrchardSpec) -> str:
    """One line: the orchard's narrowest free gap (hull included) at flight heights, and each row's."""
    from orchardnav.world.lanes import HEIGHT_RANGE, lane_gaps

    gaps = lane_gaps(spec)
    worst = min(range(len(gaps)), key=gaps.__getitem__)
    lo, hi = HEIGHT_RANGE
    per_row = " ".join(f"{g:.2f}" for g in gaps)
    return (f"narrowest gap at {lo:.1f}–{hi:.1f} m: {gaps[worst]:.2f} m (row {worst}); "
            f"rows 0–{len(gaps) - 1}: {per_row} m")


def _make(kw: dict[str, Any], values: dict[str, Any]) -> None:
    from orchardnav.world import make_orchard, save_map

    out, map_png = kw["out"], kw["map_png"]
    options = build_config(OrchardOptions, None, values)
    check_output_file(out, kw["force"])
    if map_png is not None:
        check_output_file(map_png, kw["force"], (".png",))
        if map_png.absolute() == out.absolute():
            raise OrchardNavError(f"{out}: the spec and the map would be the same file")
    spec = make_orchard(options)
    spec.save(out)
    rows = f"{spec.n_lanes} rows of {spec.row_length:.1f} m"
    typer.echo(f"{out}: {spec.preset} orchard, {len(spec.trees)} trees, {rows}")
    typer.echo(gap_line(spec))
    if map_png is not None:
        save_map(spec, map_png)
        typer.echo(f"map: {map_png}")


app.command("make")(command_with_flags(
    OrchardOptions,
    [
        param("out", Path, typer.Argument(..., help="Where to write the orchard spec (JSON).")),
        param("map_png", Path | None,
              typer.Option(None, "--map", help="Also draw a top-down map to this PNG.")),
        param("force", bool, FORCE),
    ],
    _make,
    "Make an orchard spec from a preset, season, time of day, weather and seed.",
))


@app.command("map")
def draw(
    spec_json: Path = typer.Argument(..., help="An orchard spec (JSON) from `orchardnav world make`."),
    out: Path = typer.Argument(..., help="PNG to write."),
    force: bool = FORCE,
) -> None:
    """Draw a top-down map of an orchard spec."""
    from orchardnav.world import OrchardSpec, save_map

    check_output_file(out, force, (".png",))
    spec = OrchardSpec.load(spec_json)
    save_map(spec, out)
    typer.echo(f"map: {out}")
