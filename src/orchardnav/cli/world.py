"""`orchardnav world …`: procedural orchards."""

from __future__ import annotations

import typer

app = typer.Typer(help="Procedural orchards: make specs, draw maps.", no_args_is_help=True)
