"""`orchardnav mission …`: whole-block missions, beyond the paper: the row's end recognised
from the camera (`orchardnav.imitation.row_end`)."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(help="Whole-block missions: the row's end from the camera, headland turns.",
                  no_args_is_help=True)


@app.command("row-end")
def row_end(
    workdir: Path = typer.Option(..., "--workdir", help="A VAE loop's workdir (orchardnav dagger, or "
                                                        "reproduce's W/seed_S/vae)."),
    out: Path = typer.Option(..., "--out", help="Folder for the detector (OUT/detector) and row_end.json."),
    horizon_m: float = typer.Option(3.0, help="A frame is row end when the last tree is this near, m."),
    stride: int = typer.Option(3, help="Every stride-th tick of each flight is used."),
    confirm_ticks: int = typer.Option(15, help="Ticks in a row over the threshold that raise the flag."),
    seed: int = typer.Option(0, help="Seeds the split of the flights and the fit."),
    progress: bool = typer.Option(True, help="Progress bars (on a terminal)."),
) -> None:
    """Fit a row-end detector (the loop's VAE encoder + a small head) on half of a VAE loop's
    flights, labelled from the simulator's geometry, and judge it on the other half: AUC,
    precision, recall, where the flag rises before the row's end (docs/mission.md)."""
    from orchardnav.imitation.row_end import DETECTOR_DIR, REPORT_FILE, fit_row_end

    report = fit_row_end(workdir, out, horizon_m=horizon_m, stride=stride, confirm_ticks=confirm_ticks,
                         seed=seed, progress=progress)
    h = report["held_out"]
    at = h["flag_at_m_before_end"]
    where = "-" if at["mean"] is None else f"{at['mean']:.1f} ± {at['std']:.1f} m"
    typer.echo(f"held out: AUC {h['auc']:.3f}, precision {h['precision']:.2f}, recall {h['recall']:.2f}; "
               f"flag {where} before the row's end, early on {h['early']} and missed on {h['missed']} of "
               f"{h['flights']} flights (threshold {report['threshold']:.2f})")
    typer.echo(f"detector: {Path(out).resolve() / DETECTOR_DIR}; report: {Path(out).resolve() / REPORT_FILE}")


@app.command("fly")
def fly(
    controller: Path = typer.Option(..., "--controller", help="The learned controller's run folder."),
    row_end: Path = typer.Option(..., "--row-end", help="A row-end detector (OUT/detector of mission "
                                                        "row-end)."),
    out: Path = typer.Option(..., "--out", help="Folder for mission.json and mission.png."),
    preset: str = typer.Option("walnut", help="The block: mixed, walnut or almond."),
    lanes: str | None = typer.Option(None, help="Comma-separated lanes in the order flown (default: all)."),
    row_length: float | None = typer.Option(None, help="Row length, m (default: the preset's)."),
    speed: float = typer.Option(0.6, help="Forward speed, m/s."),
    image_size: int = typer.Option(96, help="Camera width and height, px (the controller's training "
                                            "camera)."),
    watch: bool = typer.Option(True, help="The simulated pilot watches in the lanes and takes over."),
    camera_window_m: float = typer.Option(10.0, "--camera-window", help="The camera's row-end flag counts "
                                          "within this of the row's last tree by the plan (GPS), m."),
    gps_denied: bool = typer.Option(False, "--gps-denied", help="The camera alone decides the row's end "
                                    "(no window; the geofence still catches a miss)."),
    seed: int = typer.Option(0, help="Seeds the start, the gusts and the pilot."),
    progress: bool = typer.Option(True, help="Progress bars (on a terminal)."),
) -> None:
    """Fly a whole block in the simulator: the policy in each lane, the row's end seen by the
    camera, a planned headland turn into the next lane; rows completed, interventions per row,
    time (docs/mission.md)."""

    from orchardnav.cli.flags import ints
    from orchardnav.mission.block import BlockConfig, fly_block, save_mission
    from orchardnav.mission.plan import PlanConfig
    from orchardnav.models.registry import load_controller
    from orchardnav.models.row_end import load_row_end
    from orchardnav.paths import make_folder
    from orchardnav.pilot.shared_control import PilotConfig
    from orchardnav.sim.config import SimConfig
    from orchardnav.world.conditions import FlightConditions

    conditions = FlightConditions(preset=preset, row_length=row_length, speed=speed)
    plan = PlanConfig(lanes=None if lanes is None else tuple(ints(lanes, "--lanes")))
    camera = SimConfig(image_width=image_size, image_height=image_size)
    cfg = BlockConfig(conditions=conditions, plan=plan, sim=camera, pilot=PilotConfig() if watch else None,
                      camera_window_m=None if gps_denied else camera_window_m)
    agent, detector = load_controller(controller), load_row_end(row_end)
    make_folder(out, "folder", "--out")
    result, _ = fly_block(agent, detector, cfg, seed=seed, progress=progress)
    doc = {"controller": str(controller.resolve()), "row_end": str(row_end.resolve()), "preset": preset,
           "speed": speed, "seed": seed, "camera_window_m": cfg.camera_window_m}
    path = save_mission(result, conditions, out, doc)
    summary = result.summary()
    per = summary["interventions_per_row"]
    typer.echo(f"{result.outcome}: {summary['rows_completed']} of {summary['rows_planned']} rows, "
               f"{'-' if per is None else f'{per:.2f}'} interventions a row, {summary['time_s'] / 60:.1f} "
               f"min; row ends by camera {summary['ended_by_camera']}, by geofence "
               f"{summary['ended_by_geofence']}")
    typer.echo(f"results: {path.resolve()} (mission.png)")
