"""`orchardnav sim …`: fly the simulated quadrotor.

The flight flags come from `world.FlightConditions` and the camera's from `sim.SimConfig`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import FlagStyle, build_config, command_with_configs, param
from orchardnav.errors import OrchardNavError
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

app = typer.Typer(help="Fly the simulated quadrotor.", no_args_is_help=True)

CONDITION_STYLE = FlagStyle(hidden=frozenset({("preset",)}))
"""Every flight condition is a flag but the preset: ``--presets`` lists them."""
CAMERA_STYLE = FlagStyle(only=("image_width", "image_height", "max_time_s"))
"""The camera size and the time limit of the simulator's settings."""


def _expert(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    from orchardnav.pilot.demo import fly_presets

    out = kw["out"]
    if kw["frames"] < 1:  # before flying: a strip needs a frame
        raise OrchardNavError(f"--frames: must be ≥ 1, got {kw['frames']}")
    if out.exists() and not out.is_dir():
        raise OrchardNavError(f"{out}: a file, not a folder (--out is where the frames, maps and "
                              f"summary go)")
    conditions = build_config(FlightConditions, None, values["conditions"], FlightConditions(row=3),
                              CONDITION_STYLE)
    sim = build_config(SimConfig, None, values["sim"], style=CAMERA_STYLE)
    summary = fly_presets(out, [p.strip() for p in kw["presets"].split(",") if p.strip()], conditions,
                          seed=kw["seed"], n_frames=kw["frames"], sim_config=sim)
    for name, flight in summary["flights"].items():
        typer.echo(
            f"{name:7s} {flight['outcome']:9s} {flight['distance_m']:6.1f} m in {flight['time_s']:5.1f} s"
            f"  strip: {flight['strip']}  map: {flight['map']}"
        )
    typer.echo(f"summary: {out / 'summary.json'}")


app.command("expert")(command_with_configs(
    {"conditions": (FlightConditions, CONDITION_STYLE), "sim": (SimConfig, CAMERA_STYLE)},
    [
        param("out", Path,
              typer.Option(Path("outputs/expert"), help="Folder for frames, maps and the summary.")),
        param("presets", str,
              typer.Option("mixed,walnut,almond", help="Comma-separated presets, one row each.")),
        param("seed", int, typer.Option(0, help="Seeds the flights (start offset, gusts) and the pilot.")),
        param("frames", int, typer.Option(8, help="Camera frames in each strip.")),
    ],
    _expert,
    "The simulated pilot flies one row of each preset (default row 3): frame strips, top-down maps, "
    "a summary.",
))
