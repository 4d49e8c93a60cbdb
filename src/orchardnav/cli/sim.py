"""`orchardnav sim …` and `orchardnav demo`."""

from __future__ import annotations

import typer

app = typer.Typer(help="Fly the simulated quadrotor.", no_args_is_help=True)


def demo() -> None:
    """Run the main job on built-in defaults."""
    raise typer.Exit(0)
