"""`orchardnav data …`: import, inspect, merge and export flight datasets."""

from __future__ import annotations

import typer

app = typer.Typer(help="Flight datasets: import, inspect, merge, export.", no_args_is_help=True)
