"""`orchardnav bench …`: benchmarks that print one JSON object each."""

from __future__ import annotations

import json

import typer

app = typer.Typer(help="Benchmarks printing JSON.", no_args_is_help=True)


def emit(result: dict, as_json: bool) -> None:
    """Print a benchmark result: JSON on one line, or `key: value` lines."""
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
