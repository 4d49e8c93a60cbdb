"""`orchardnav monitor fit|assist`: a risk monitor fitted, chosen and judged on a VAE loop's
flights, and flown beside the policy to alert the pilot (`orchardnav.eval.monitor`)."""

from __future__ import annotations

from pathlib import Path

import typer

from orchardnav.cli.flags import WORKERS_HELP, ints

app = typer.Typer(help="A camera-based risk monitor that foretells the pilot's take-overs.",
                  no_args_is_help=True)


@app.command("fit")
def fit(
    workdir: Path = typer.Option(..., "--workdir", help="A VAE loop's workdir (orchardnav dagger, or "
                                                        "reproduce's W/seed_S/vae)."),
    out: Path = typer.Option(..., "--out", help="Folder for the monitor, monitor.json and monitor.png."),
    iterations: str = typer.Option("", help="Comma-separated policies K (iter_K/policy) to watch, "
                                            "each judged on iteration K+1's flights (default: all)."),
    horizon_s: float = typer.Option(2.0, help="A tick this close before a take-over is risky, s."),
    false_alarms: float = typer.Option(2.0, "--false-alarms-per-100m",
                                       help="False alarms per 100 m the threshold may give on the "
                                            "choice flights."),
    seed: int = typer.Option(0, help="Seeds the reference latents and the choice/held-out split."),
    progress: bool = typer.Option(True, help="Progress bars (on a terminal)."),
) -> None:
    """Fit a camera-based risk monitor to a VAE loop's policies (reconstruction error, latent
    distance, ensemble spread, |command|), choose the alarm's score and threshold on half the
    recorded flights and judge every score on the other half against the pilot's take-overs:
    AUC, lead time, false alarms per 100 m. Writes OUT/monitor (the monitor), OUT/monitor.json
    and OUT/monitor.png."""
    from orchardnav.imitation.monitor import monitor_loop

    ks = ints(iterations, "--iterations") if iterations.strip() else None
    report = monitor_loop(workdir, out, ks, horizon_s=horizon_s, budget_per_100m=false_alarms,
                          seed=seed, progress=progress)
    alarm = report["alarm"]
    held = report["scores"][alarm["score"]]["held_out"]
    for name, doc in report["scores"].items():
        h = doc["held_out"]
        auc = "-" if h["auc"] is None else f"{h['auc']:.3f}"
        typer.echo(f"{name:>9}: held-out AUC {auc}, {h['foretold']}/{h['takeovers']} take-overs "
                   f"foretold, {h['false_alarms_per_100m'] or 0:.2f} false alarms per 100 m")
    lead = held["lead_time_s_median"]
    typer.echo(f"alarm: {alarm['score']} ≥ {alarm['threshold']:.4g}"
               + (f", median lead time {lead:.2f} s" if lead is not None else ""))
    typer.echo(f"report: {Path(out).resolve() / 'monitor.json'}")


@app.command("assist")
def assist(
    monitor: Path = typer.Option(..., "--monitor", help="A fitted monitor (monitor fit's OUT/monitor)."),
    controller: Path = typer.Option(..., "--controller", help="The VAE controller's run folder it watches."),
    out: Path = typer.Option(..., "--out", help="Folder for without/, with/ and assist.json."),
    rows: str = typer.Option("6,7", help="Comma-separated rows (mixed: 0-5 train, 6-7 unseen)."),
    flights: int = typer.Option(4, help="Flights per row, each flown with and without the monitor."),
    row_length: float = typer.Option(20.0, help="Row length, m."),
    missing_rate: float | None = typer.Option(None, help="Probability that a tree is missing, in [0, 1); "
                                                         "default: the preset's."),
    speed: float = typer.Option(0.6, help="Forward speed, m/s (paper: 0.6, 0.8, 1.0)."),
    image_size: int = typer.Option(96, help="Camera width and height, px."),
    seed: int = typer.Option(0, help="Seeds the flights (the same in both arms)."),
    pilot: str = typer.Option("default", help="The simulated pilot: default, late, inconsistent or "
                                              "fitted:DATASET (docs/dagger.md)."),
    workers: int | None = typer.Option(None, help=WORKERS_HELP),
    progress: bool = typer.Option(True, help="Progress bars (on a terminal)."),
) -> None:
    """Fly the same flights twice with the simulated pilot watching: unassisted, and alerted by
    the monitor (an alerted pilot reacts sooner). Prints and writes collisions, pilot ticks,
    take-overs, alarms and the spread of the pilot's reactions in each arm."""
    from orchardnav.eval.monitor import assist_check
    from orchardnav.eval.pilot_fit import pilot_config
    from orchardnav.eval.rollout import RolloutConfig
    from orchardnav.sim.config import SimConfig
    from orchardnav.world.conditions import FlightConditions

    cfg = RolloutConfig(sim=SimConfig(image_width=image_size, image_height=image_size),
                        pilot=pilot_config(pilot), record=False, assist=str(monitor))
    conditions = FlightConditions(row_length=row_length, missing_rate=missing_rate, speed=speed)
    report = assist_check(controller, monitor, out, conditions, ints(rows, "--rows"), flights, seed, cfg,
                          workers, progress)
    for arm, a in report["arms"].items():
        spread = "-" if a["reaction_s_std"] is None else f"{a['reaction_s_std']:.3f}"
        typer.echo(f"{arm:>7}: {a['collisions']} collisions, {a['pilot_ticks']} pilot ticks of {a['ticks']}, "
                   f"{a['takeovers']} take-overs, {a['alarms']} alarms, reaction spread {spread} s")
    typer.echo(f"report: {Path(out).resolve() / 'assist.json'}")
