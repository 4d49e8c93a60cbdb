"""`orchardnav`: one command, with a sub-command per stage. Thin: parse, call, print."""

from __future__ import annotations

import logging
import sys

import typer

from orchardnav.errors import OrchardNavError

app = typer.Typer(
    name="orchardnav",
    help="Vision-based quadrotor navigation in orchard rows by intervention-based imitation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _register() -> None:
    from orchardnav.cli import (
        bench,
        dagger,
        data,
        export,
        fly,
        mission,
        monitor,
        reproduce,
        sim,
        train,
        world,
    )
    from orchardnav.cli import eval as eval_cli

    app.add_typer(world.app, name="world")
    app.add_typer(sim.app, name="sim")
    app.add_typer(data.app, name="data")
    app.add_typer(train.app, name="train")
    app.add_typer(bench.app, name="bench")
    app.command("demo")(dagger.demo)
    app.command("dagger")(dagger.dagger)
    app.command("reproduce")(reproduce.reproduce)
    app.command("export")(export.export)
    app.command("fly")(fly.fly)
    app.add_typer(monitor.app, name="monitor")
    app.add_typer(mission.app, name="mission")
    app.add_typer(eval_cli.app, name="eval")


_register()


def run(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default: the process's) and return its exit code.

    A project error becomes one line on stderr and exit code 2. Commands check the user's paths
    at the edge, naming the flag or file at fault; an OS error on a path that slipped past those
    checks (permission denied, disk full) is the last line of defence: one line naming the
    file, exit code 2, no traceback.
    """
    try:
        app(args=argv, prog_name="orchardnav")
    except SystemExit as exc:  # click ends every command this way
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except OrchardNavError as exc:
        print(f"orchardnav: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.filename is None:  # not about a path (a broken pipe, a socket): a bug to see
            raise
        print(f"orchardnav: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


def main() -> None:
    """Entry point of the ``orchardnav`` command (see `run`)."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL's start-up notice
    sys.exit(run())


if __name__ == "__main__":
    main()
