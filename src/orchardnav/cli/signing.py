"""`orchardnav signing …`: MAVLink 2 signing keys for `fly --signing-key` and `sim serve --signing-key`."""

from __future__ import annotations

from pathlib import Path

import typer

from orchardnav.errors import OrchardNavError

app = typer.Typer(help="MAVLink 2 signing keys (docs/deploy.md, Link security).", no_args_is_help=True)


def _describe(key: bytes, path: Path) -> None:
    import base64

    typer.echo(f"key file: {path}")
    typer.echo(f"hex:      {key.hex()}")
    typer.echo(f"base64:   {base64.b64encode(key).decode()}")


@app.command("make")
def make(
    path: Path = typer.Argument(..., help="Key file to write (mode 0600)."),
    force: bool = typer.Option(False, help="Replace an existing key file."),
    passphrase: bool = typer.Option(False, help="Derive the key from a passphrase (asked for, twice) "
                                    "as SHA-256 of it, as MAVProxy's `signing setup` and Mission "
                                    "Planner do; default: 32 random bytes."),
) -> None:
    """Make a signing key: 32 random bytes (or SHA-256 of a passphrase) in a file only you may
    read; print it as hex and base64."""
    from orchardnav.deploy.signing import make_key, passphrase_key

    if path.exists() and not force:  # before asking for a passphrase
        raise OrchardNavError(f"signing key {path}: exists; --force replaces it (and every end using "
                              f"the old key must get the new one)")
    key = None
    if passphrase:
        phrase = typer.prompt("passphrase", hide_input=True, confirmation_prompt=True)
        if len(phrase) < 12:
            raise OrchardNavError(f"--passphrase: at least 12 characters, got {len(phrase)}")
        key = passphrase_key(phrase)
    _describe(make_key(path, force=force, key=key), path)
    typer.echo("Give both ends the same file (fly --signing-key, sim serve --signing-key); an autopilot "
               "gets the key from a ground station (docs/deploy.md, Link security).")


@app.command("show")
def show(path: Path = typer.Argument(..., help="A key file.")) -> None:
    """Print a key file's key as hex and base64 (to type it into a ground station)."""
    from orchardnav.deploy.signing import load_key

    _describe(load_key(path), path)
