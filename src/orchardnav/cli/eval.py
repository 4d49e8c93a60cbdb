"""`orchardnav eval …`: fly a trained controller and measure it; plots and t-tests from saved JSON.

``eval fly``'s flight flags come from `world.FlightConditions` (``--preset``, ``--season``,
``--speed``, …) and its camera flags from `sim.SimConfig`, so they never disagree with the
configs.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.dagger import (
    CAMERA,
    MEMORY,
    MEMORY_STRIDE,
    PAPER_POLICY,
    PILOT,
    PROFILE_STYLE,
    SCHEDULE,
    chosen_profile,
)
from orchardnav.cli.flags import (
    ADDRESS,
    BACKEND,
    RUNTIME,
    WORKERS_HELP,
    FlagStyle,
    build_config,
    chosen_backend,
    command_with_configs,
    command_with_flags,
    ints,
    param,
)
from orchardnav.errors import OrchardNavError
from orchardnav.eval.evaluate import EVAL_ROWS, evaluate
from orchardnav.imitation.profile import PROFILES, DaggerProfile
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

app = typer.Typer(help="Evaluate controllers: flights, metrics, plots, t-tests.", no_args_is_help=True)

CONDITION_STYLE = FlagStyle(hidden=frozenset({("row",)}))
"""Every flight condition is a flag but the row: ``--rows`` lists the rows to fly."""
CAMERA_STYLE = FlagStyle(only=("image_width", "image_height", "max_time_s"))
"""The camera size and the time limit of the simulator's settings."""


def _fly(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    from orchardnav.eval.rollout import RolloutConfig

    backend = chosen_backend(kw["backend"], kw["workers"], kw["address"])
    conditions = build_config(FlightConditions, None, values["conditions"], style=CONDITION_STYLE)
    sim = build_config(SimConfig, None, values["sim"], style=CAMERA_STYLE)
    doc = evaluate(kw["controller"], kw["out"], conditions, rows=ints(kw["rows"], "--rows"),
                   flights_per_row=kw["flights"], watch=kw["watch"], seed=kw["seed"],
                   rollout=RolloutConfig(sim=sim, record=False, runtime=kw["runtime"]), workers=backend)
    typer.echo(json.dumps(doc["rollouts"], indent=1))
    typer.echo(f"results: {Path(kw['out']).resolve()}")


app.command("fly")(command_with_configs(
    {"conditions": (FlightConditions, CONDITION_STYLE), "sim": (SimConfig, CAMERA_STYLE)},
    [
        param("controller", Path,
              typer.Option(..., "--controller", help="Run folder of a trained controller.")),
        param("out", Path, typer.Option(..., "--out", help="Folder for flights/, maps/ and metrics.json.")),
        param("rows", str, typer.Option(
            ",".join(map(str, EVAL_ROWS)), help="Comma-separated rows (mixed: 0-5 train, 6-7 unseen).")),
        param("flights", int, typer.Option(1, help="Flights per row.")),
        param("watch", bool, typer.Option(True, help="The pilot watches and takes over (else: nobody).")),
        param("seed", int, typer.Option(0, help="Seeds the flights.")),
        param("workers", int | None, typer.Option(None, help=WORKERS_HELP)),
        BACKEND,
        ADDRESS,
        RUNTIME,
    ],
    _fly,
    "Fly CONTROLLER along rows and write per-flight and pooled metrics and a map per flight.",
))


def _seeds(kw: dict[str, Any], values: dict[str, Any]) -> None:
    from orchardnav.imitation.seeds import SEEDS_FILE, format_table, run_seeds

    if kw["pilot"].startswith("human"):
        raise OrchardNavError("--pilot human: a person flies one loop, in a window (orchardnav dagger)")
    backend = chosen_backend(kw["backend"], kw["workers"], kw["address"])
    profile = chosen_profile(kw, values, SWEEP_STYLE)
    table = run_seeds(kw["workdir"], profile, ints(kw["seeds"], "--seeds"), backend, kw["progress"])
    typer.echo(format_table(table))
    typer.echo(f"results: {Path(kw['workdir']).resolve() / SEEDS_FILE} (seeds.png, seed_S/)")


SWEEP_STYLE = dataclasses.replace(
    PROFILE_STYLE, only=tuple(k for k in PROFILE_STYLE.only or () if k != "seed"))
"""The loop's flags but ``--seed``: ``--seeds`` lists them."""

app.command("seeds")(command_with_flags(
    DaggerProfile,
    [
        param("workdir", Path, typer.Option(..., "--workdir", help="Folder of the sweep: seed_S/ per seed.")),
        param("seeds", str, typer.Option("0,1,2", help="Comma-separated seeds, one loop run each.")),
        param("profile", str, typer.Option("quick", help=f"One of {', '.join(PROFILES)}.")),
        param("workers", int | None, typer.Option(None, help=WORKERS_HELP)),
        BACKEND,
        ADDRESS,
        CAMERA,
        PAPER_POLICY,
        SCHEDULE,
        MEMORY,
        MEMORY_STRIDE,
        PILOT,
        param("progress", bool, typer.Option(True, help="Progress bars (on a terminal).")),
    ],
    _seeds,
    "Run the imitation loop once per seed (resumable) and print its results per seed with their "
    "mean and spread, and Welch's t-test of the last iteration against the first.",
    SWEEP_STYLE,
))


@app.command()
def plots(workdir: Path = typer.Argument(..., help="A dagger workdir.")) -> None:
    """Redraw a dagger workdir's intervention-rate box plot and command histograms from its JSON."""
    from orchardnav.imitation.loop import draw_plots

    for path in draw_plots(workdir):
        typer.echo(str(path))


def _rates(path: Path) -> list[float]:
    from orchardnav.data.schema import read_json

    doc = read_json(path)
    try:
        rates = doc["rollouts"]["intervention_rates"]
    except (KeyError, TypeError):
        raise OrchardNavError(f"{path}: no rollouts.intervention_rates (a metrics.json of agent flights "
                              f"from `eval fly` or an iteration ≥ 1 of `dagger`)") from None
    if not isinstance(rates, list) or len(rates) < 2:
        raise OrchardNavError(f"{path}: a t-test needs ≥ 2 flights' intervention rates, got {rates!r}")
    return [float(r) for r in rates]


@app.command()
def ttest(
    a: Path = typer.Argument(..., help="metrics.json of controller A (or an iteration)."),
    b: Path = typer.Argument(..., help="metrics.json of controller B."),
) -> None:
    """Welch's t-test on the per-flight intervention rates of two metrics files."""
    from orchardnav.eval.metrics import welch_ttest

    typer.echo(json.dumps(welch_ttest(_rates(a), _rates(b))))


def named_runs(text: str) -> dict[str, Path]:
    """``NAME=RUN,NAME=RUN`` → {name: run folder}, in order; one clear error for a bad entry."""
    runs: dict[str, Path] = {}
    for item in (t.strip() for t in text.split(",")):
        name, sep, run = item.partition("=")
        if not sep or not name or not run or name in runs:
            raise OrchardNavError(f"--controllers: expected distinct NAME=RUN_FOLDER entries separated by "
                                  f"commas, got {item!r}")
        runs[name] = Path(run)
    return runs


@app.command()
def gaps(
    controllers: str = typer.Option(..., "--controllers", help="NAME=RUN,NAME=RUN: the controllers, the "
                                                               "first the reference (e.g. mlp=…,memory=…)."),
    out: Path = typer.Option(..., "--out", help="Folder for NAME/alone/, NAME/watched/ and gaps.json."),
    rows: str = typer.Option("6,7", help="Comma-separated rows (mixed: 0-5 train, 6-7 unseen)."),
    flights: int = typer.Option(4, help="Flights per row, each flown alone and watched by every controller."),
    missing_rate: float = typer.Option(0.25, help="Probability that a tree is missing, in [0, 1)."),
    row_length: float = typer.Option(20.0, help="Row length, m."),
    orchard_seed: int = typer.Option(0, help="Seed of the orchard's layout (which trees are missing)."),
    image_size: int = typer.Option(96, help="Camera width and height, px."),
    seed: int = typer.Option(0, help="Seeds the flights (the same for every controller)."),
    workers: int | None = typer.Option(None, help=WORKERS_HELP),
    progress: bool = typer.Option(True, help="Progress bars (on a terminal)."),
) -> None:
    """Fly controllers on the same flights in rows with missing trees, alone and under the pilot's
    watch: distance before a failure, failures at a gap (docs/memory.md)."""
    from orchardnav.eval.gaps import REPORT_FILE, gap_check
    from orchardnav.eval.rollout import RolloutConfig

    conditions = FlightConditions(missing_rate=missing_rate, row_length=row_length, orchard_seed=orchard_seed)
    cfg = RolloutConfig(sim=SimConfig(image_width=image_size, image_height=image_size), record=False)
    report = gap_check(named_runs(controllers), out, conditions, ints(rows, "--rows"), flights, seed, cfg,
                       workers, progress)
    for name, arm in report["arms"].items():
        a, w = arm["alone"], arm["watched"]
        per = "-" if w["gap_failures_per_100m"] is None else f"{w['gap_failures_per_100m']:.2f}"
        typer.echo(f"{name:>10}: alone {a['distance_m']['mean']:.1f} m before a failure ({a['completed']}/"
                   f"{a['flights']} completed, {a['collisions_at_gap']} of {a['collisions']} collisions at a "
                   f"gap); watched {w['failures']} failures, {w['failures_at_gap']} at a gap "
                   f"({per} per 100 m)")
    for name, d in report["paired"].items():
        cells = [f"{what} {d[k]['mean']:+.2f} (p {_p_value(d[k]['ttest']['p'])})" for what, k in
                 (("alone m", "alone_distance_m"), ("watched failures", "watched_failures"),
                  ("at a gap", "watched_gap_failures"))]
        typer.echo(f"{name:>10}: less {report['reference']}, flight by flight: {', '.join(cells)}")
    typer.echo(f"report: {Path(out).resolve() / REPORT_FILE}")


def _p_value(p: float | None) -> str:
    return "-" if p is None else f"{p:.2g}"


@app.command()
def calibrate(
    out: Path = typer.Option(..., "--out", help="Folder for calibration.json, calibration.md, the flights."),
    presets: str = typer.Option("mixed,walnut,almond", help="Comma-separated orchard presets."),
    seasons: str = typer.Option("spring,summer,autumn,winter", help="Comma-separated seasons."),
    controllers: str = typer.Option("builtin:straight,builtin:weave,builtin:random",
                                    help="Comma-separated reference controllers flown with the pilot "
                                         "watching (builtin:… or run folders)."),
    rows: str | None = typer.Option(None, help="Comma-separated rows of each preset (default: every row)."),
    flights: int = typer.Option(1, help="Flights per row, controller and season."),
    row_length: float = typer.Option(30.0, help="Row length, m."),
    speed: float = typer.Option(0.6, help="Forward speed, m/s."),
    image_size: int = typer.Option(64, help="Camera width and height, px (the references do not look)."),
    seed: int = typer.Option(0, help="Seeds the flights (the same for every controller)."),
    workers: int | None = typer.Option(None, help=WORKERS_HELP),
    progress: bool = typer.Option(True, help="A progress bar (on a terminal)."),
) -> None:
    """The instrument's calibration: per preset and season, the pilot alone and each reference
    controller with the pilot watching: its share of ticks, distance between failures, collisions
    (which must be 0); whether the place tells a bad controller from a good one (docs/dagger.md)."""
    from orchardnav.eval.calibration import TABLE_FILE
    from orchardnav.eval.calibration import calibrate as run
    from orchardnav.eval.rollout import RolloutConfig

    names = [c.strip() for c in controllers.split(",") if c.strip()]
    conditions = FlightConditions(row_length=row_length, speed=speed)
    cfg = RolloutConfig(sim=SimConfig(image_width=image_size, image_height=image_size), record=False)
    places = [p.strip() for p in presets.split(",")], [s.strip() for s in seasons.split(",")]
    lanes = None if rows is None else ints(rows, "--rows")
    report = run(out, *places, names, lanes, flights, conditions, seed, cfg, workers, progress)
    typer.echo((out / TABLE_FILE).read_text().rstrip())
    typer.echo(f"collisions with the pilot watching: {report['collisions_watched']}; "
               f"with the pilot alone: {report['pilot_alone_collisions']}")
