"""`orchardnav`: one command, with a sub-command per stage. Thin: parse, call, print.

Every way a command ends early is one line on stderr: a project error or a bad command line
(exit code 2), or Ctrl-C (exit code 130), which names what a rerun does.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from typing import Any

import typer

from orchardnav.errors import OrchardNavError

try:
    from typer import TyperException as CommandLineError  # typer ≥ 0.22 runs on its own click
except ImportError:  # pragma: no cover (older typer)
    from click import ClickException as CommandLineError

INTERRUPTED = 130
"""Exit code after Ctrl-C (128 + SIGINT), as a shell reports a process that SIGINT ended."""
RESUMING = frozenset({"dagger", "demo", "reproduce", "eval fly", "eval seeds", "eval gaps"})
"""Commands that go on where they stopped when rerun the same way (what is done is read back)."""
WITH_RESUME = frozenset({"train"})
"""Commands whose ``--resume`` goes on from the last checkpoint."""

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
        signing,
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
    app.add_typer(signing.app, name="signing")
    app.add_typer(monitor.app, name="monitor")
    app.add_typer(mission.app, name="mission")
    app.add_typer(eval_cli.app, name="eval")


def interrupted_line(command: str) -> str:
    """What Ctrl-C prints for ``command`` (its path after ``orchardnav``, e.g. ``eval fly``).

    Every file a command writes is written whole or not at all (atomic writes, the crash-safe
    recorder), so what the line says a rerun does holds wherever the command was stopped.
    """
    head = command.partition(" ")[0]
    if command in RESUMING or head in RESUMING:
        return "orchardnav: interrupted; rerun the same command to resume"
    if head in WITH_RESUME:
        return "orchardnav: interrupted; rerun the same command with --resume to go on from the last epoch"
    return "orchardnav: interrupted; nothing half-written is left, rerun the same command to start again"


def command_of(argv: list[str]) -> str:
    """The sub-command ``argv`` names (``"eval fly"``), "" where it names none."""
    group: Any = typer.main.get_command(app)
    names: list[str] = []
    for arg in argv:
        sub = getattr(group, "commands", {}).get(arg)
        if sub is None:
            break
        names.append(arg)
        group = sub
    return " ".join(names)


BROKEN_PIPE = 128 + signal.SIGPIPE
"""Exit code when the output's reader closed the pipe (141, as a shell reports it)."""


def _usage_line(exc: Any) -> str:
    """A bad command line (a missing or unknown option, a value of the wrong type) as one line."""
    ctx = getattr(exc, "ctx", None)
    where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    return f"orchardnav: error: {' '.join(exc.format_message().split()).rstrip('.')}{where}"


def _interrupt_swallowed(unraisable: Any) -> None:
    """Ctrl-C landing in a finalizer or weakref callback is "ignored" by Python, and the command
    would go on: deliver it again a moment later, once that callback has returned, to be raised
    where it can end the command."""
    if issubclass(unraisable.exc_type, KeyboardInterrupt):
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
    else:
        sys.__unraisablehook__(unraisable)


def run(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default: the process's) and return its exit code.

    A project error becomes one line on stderr and exit code 2, and so does a bad command line
    (click's usage errors). Commands check the user's paths at the edge, naming the flag or
    file at fault; an OS error on a path that slipped past those checks (permission denied,
    disk full) is the last line of defence: one line naming the file, exit code 2, no
    traceback. Ctrl-C is one line saying what a rerun does (`interrupted_line`), exit code 130; a
    reader that closes the pipe (`| head`) ends the command quietly, exit code 141.
    """
    args = sys.argv[1:] if argv is None else list(argv)
    command = typer.main.get_command(app)
    before = sys.unraisablehook
    sys.unraisablehook = _interrupt_swallowed
    try:
        with command.make_context("orchardnav", args) as ctx:
            command.invoke(ctx)
    except typer.Exit as exc:  # --help, or a command's own exit code
        return exc.exit_code
    except typer.Abort:  # Ctrl-C at a prompt
        print(interrupted_line(command_of(args)), file=sys.stderr)
        return INTERRUPTED
    except CommandLineError as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # a group named alone: its help
            typer.echo(exc.ctx.get_help())  # type: ignore[attr-defined]
        else:
            print(_usage_line(exc), file=sys.stderr)
        return exc.exit_code
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        print(interrupted_line(command_of(args)), file=sys.stderr)
        return INTERRUPTED
    except OrchardNavError as exc:
        print(f"orchardnav: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`orchardnav … | head`): stop quietly, as
        # a shell's own tools do; stdout goes to /dev/null so the exit's flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return BROKEN_PIPE
    except OSError as exc:
        if exc.filename is None:  # not about a path (a broken pipe, a socket): a bug to see
            raise
        print(f"orchardnav: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    finally:
        sys.unraisablehook = before
    return 0


def main() -> None:
    """Entry point of the ``orchardnav`` command (see `run`)."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL's start-up notice
    sys.exit(run())


try:
    _register()  # imports torch, MuJoCo …: seconds in which Ctrl-C is as likely as later
except KeyboardInterrupt:
    print(interrupted_line(""), file=sys.stderr)
    raise SystemExit(INTERRUPTED) from None


if __name__ == "__main__":
    main()
