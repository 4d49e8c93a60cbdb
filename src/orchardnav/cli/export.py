"""`orchardnav export`: a controller's run folder → one ONNX graph (`orchardnav.deploy`)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import typer

from orchardnav.errors import OrchardNavError


def export(
    run: Path = typer.Argument(..., help="A VAE-controller (policy) or DroNet run folder."),
    out: Path = typer.Argument(..., help="The .onnx file to write."),
    frame: str = typer.Option("480x640", "--frame-size",
                              help="Camera frame HEIGHTxWIDTH the graph takes, px (the drone's camera)."),
    check: Path | None = typer.Option(None, help="Dataset whose frames the export is checked on "
                                                 "(default: --calibration's, else random frames)."),
    int8: bool = typer.Option(False, "--int8", help="Also write OUT's stem + '-int8.onnx', static QDQ int8."),
    calibration: Path | None = typer.Option(None, help="Dataset of recorded flights to calibrate int8 on."),
    check_flights: int = typer.Option(4, help="With --int8: simulated flights each file flies for the "
                                              "closed-loop check (0: none)."),
    check_row_length: float = typer.Option(20.0, help="Row length of those flights, m."),
    workers: int | None = typer.Option(None, help="Processes for those flights (default: the cores)."),
    force: bool = typer.Option(False, "--force", help="Overwrite OUT (and its -int8.onnx and .json) if "
                                                      "they exist."),
) -> None:
    """Export a controller as one ONNX graph from the uint8 camera frame (and the state) to the
    command, resize and normalisation inside; checked against torch. --int8 adds a calibrated
    int8 file, its command error and a closed-loop check beside fp32. A report goes to OUT.json."""
    from orchardnav.cli.flags import frame_size
    from orchardnav.data.schema import write_json_atomic
    from orchardnav.deploy.export import recorded_ticks
    from orchardnav.deploy.quantize import closed_loop_check, quantize_int8
    from orchardnav.models.onnx_export import export_onnx
    from orchardnav.world.conditions import FlightConditions

    hw = frame_size(frame)
    int8_out = out.with_name(f"{out.stem}-int8.onnx")
    written = [out, *([int8_out] if int8 else []), out.with_suffix(".json")]
    if not force and (there := [str(p) for p in written if p.exists()]):
        raise OrchardNavError(f"{', '.join(there)}: already there; pass --force to overwrite")
    if int8 and calibration is None:
        raise OrchardNavError("--int8 needs --calibration DATASET: recorded frames to set the int8 ranges")
    if check_flights < 0:
        raise OrchardNavError(f"--check-flights must be ≥ 0, got {check_flights}")
    for name, path in (("--check", check), ("--calibration", calibration)):
        if path is not None and not Path(path).is_dir():
            raise OrchardNavError(f"{name} {path}: no such dataset folder")
    source = check or calibration
    ticks = recorded_ticks(source, 64, hw, seed=2) if source is not None else None
    report = {"fp32": export_onnx(run, out, frame_hw=hw, check=ticks)}
    typer.echo(f"{out}: fp32, max |ONNX − torch| {report['fp32']['check']['max_abs_diff']:.1e} "
               f"on {report['fp32']['check']['frames']} frames")
    if int8:
        report["int8"] = quantize_int8(out, int8_out, recorded_ticks(calibration, 128, hw, seed=0),
                                       recorded_ticks(calibration, 64, hw, seed=1))
        err = report["int8"]["command_error"]
        typer.echo(f"{int8_out}: int8, command error against fp32 mean {err['mean_abs']:.4f}, "
                   f"max {err['max_abs']:.4f}")
        if check_flights:
            with tempfile.TemporaryDirectory() as flights:
                loop = closed_loop_check(out, int8_out, flights, check_flights,
                                         conditions=FlightConditions(row_length=check_row_length),
                                         workers=workers)
            report["int8"]["closed_loop"] = loop
            typer.echo(f"closed loop, {check_flights} flights each: distance before failure fp32 "
                       f"{loop['fp32']['mean_m']:.1f} m, int8 {loop['int8']['mean_m']:.1f} m "
                       f"({'within' if loop['passed'] else 'NOT within'} 10 % of fp32)")
    write_json_atomic(out.with_suffix(".json"), report)
    typer.echo(f"report: {out.with_suffix('.json')}")
