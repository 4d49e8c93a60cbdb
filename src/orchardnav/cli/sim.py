"""`orchardnav sim …`: fly the simulated quadrotor.

The flight flags come from `world.FlightConditions` and the camera's from `sim.SimConfig`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import FlagStyle, build_config, command_with_configs, param
from orchardnav.errors import OrchardNavError
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

app = typer.Typer(help="Fly the simulated quadrotor.", no_args_is_help=True)

CONDITION_STYLE = FlagStyle(hidden=frozenset({("preset",)}))
"""Every flight condition is a flag but the preset: ``--presets`` lists them."""
CAMERA_STYLE = FlagStyle(only=("image_width", "image_height", "max_time_s"))
"""The camera size and the time limit of the simulator's settings."""


def _expert(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    from orchardnav.pilot.demo import fly_presets

    out = kw["out"]
    if kw["frames"] < 1:  # before flying: a strip needs a frame
        raise OrchardNavError(f"--frames: must be ≥ 1, got {kw['frames']}")
    if out.exists() and not out.is_dir():
        raise OrchardNavError(f"{out}: a file, not a folder (--out is where the frames, maps and "
                              f"summary go)")
    conditions = build_config(FlightConditions, None, values["conditions"], FlightConditions(row=3),
                              CONDITION_STYLE)
    sim = build_config(SimConfig, None, values["sim"], style=CAMERA_STYLE)
    summary = fly_presets(out, [p.strip() for p in kw["presets"].split(",") if p.strip()], conditions,
                          seed=kw["seed"], n_frames=kw["frames"], sim_config=sim)
    for name, flight in summary["flights"].items():
        typer.echo(
            f"{name:7s} {flight['outcome']:9s} {flight['distance_m']:6.1f} m in {flight['time_s']:5.1f} s"
            f"  strip: {flight['strip']}  map: {flight['map']}"
        )
    typer.echo(f"summary: {out / 'summary.json'}")


app.command("expert")(command_with_configs(
    {"conditions": (FlightConditions, CONDITION_STYLE), "sim": (SimConfig, CAMERA_STYLE)},
    [
        param("out", Path,
              typer.Option(Path("outputs/expert"), help="Folder for frames, maps and the summary.")),
        param("presets", str,
              typer.Option("mixed,walnut,almond", help="Comma-separated presets, one row each.")),
        param("seed", int, typer.Option(0, help="Seeds the flights (start offset, gusts) and the pilot.")),
        param("frames", int, typer.Option(8, help="Camera frames in each strip.")),
    ],
    _expert,
    "The simulated pilot flies one row of each preset (default row 3): frame strips, top-down maps, "
    "a summary.",
))


def _serve(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    import signal

    from orchardnav.deploy.link import mavlink_address
    from orchardnav.deploy.vehicle import SimVehicle
    from orchardnav.pilot.shared_control import PilotConfig

    mavlink_address(kw["mavlink"])
    if kw["pilot"] not in ("simulated", "none"):
        raise OrchardNavError(f"--pilot: 'simulated' or 'none', got {kw['pilot']!r}")
    conditions = build_config(FlightConditions, None, values["conditions"], FlightConditions(),
                              SERVE_STYLE)
    sim = build_config(SimConfig, None, values["sim"], style=CAMERA_STYLE)
    pilot = PilotConfig() if kw["pilot"] == "simulated" else None
    vehicle = SimVehicle(kw["mavlink"], conditions, sim, pilot,
                         seed=kw["seed"], camera_out=kw["camera_out"], in_air=kw["in_air"],
                         log=typer.echo, block=kw["block"])
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    camera = f", camera on {vehicle.camera.url}" if vehicle.camera else ""
    typer.echo(f"serving a PX4 vehicle on {kw['mavlink']}{camera}: {conditions.preset} row {conditions.row}, "
               f"{conditions.row_length:g} m", )
    try:
        vehicle.serve(lambda: bool(stopping), kw["max_time"])
    finally:
        vehicle.close()
    typer.echo(json.dumps(vehicle.summary()))


SERVE_STYLE = FlagStyle()
"""Every flight condition is a flag, the preset too."""

app.command("serve")(command_with_configs(
    {"conditions": (FlightConditions, SERVE_STYLE), "sim": (SimConfig, CAMERA_STYLE)},
    [
        param("mavlink", str, typer.Option("udpout:127.0.0.1:14540", help="The vehicle's MAVLink address "
                                           "(udpout: sends to a listening client, as PX4 SITL does).")),
        param("camera_out", str | None, typer.Option(None, help="Serve the camera on orchardnav://HOST:PORT "
                                                     "(fly --camera reads it).")),
        param("pilot", str, typer.Option("simulated", help="simulated: the pilot watches and takes over "
                                         "by switching to POSCTL; none: nobody does.")),
        param("in_air", bool, typer.Option(False, help="Start armed in the air in POSCTL, as after the "
                                           "pilot's take-off (default: on the ground, disarmed).")),
        param("block", bool, typer.Option(False, help="A whole block is flown (fly --mission): no landing "
                                          "past the row's end; the pilot watches the lane the drone is in.")),
        param("seed", int, typer.Option(0, help="Seeds the flight (start offset, gusts) and the pilot.")),
        param("max_time", float | None, typer.Option(None, help="Stop serving after this long, s.")),
    ],
    _serve,
    "The simulator as a PX4 vehicle over MAVLink, in real time: telemetry, commands, offboard "
    "setpoints, the simulated pilot's take-overs by mode switch, the camera stream.",
))


def _fly(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    from orchardnav.models.checkpoint import read_run_config
    from orchardnav.models.onnx_runtime import is_onnx_file
    from orchardnav.models.registry import load_controller, model_entry
    from orchardnav.pilot.human import GamepadMap
    from orchardnav.teleop.devices import default_map_path
    from orchardnav.teleop.session import PILOT_KINDS, fly_session

    pilot = kw["pilot"]
    if pilot not in PILOT_KINDS:
        raise OrchardNavError(f"--pilot: one of {', '.join(PILOT_KINDS)}, got {pilot!r}")
    if (kw["calibrate"] or kw["map"] is not None) and pilot != "gamepad":
        flag = "--calibrate" if kw["calibrate"] else "--map"
        raise OrchardNavError(f"{flag}: for a gamepad; add --pilot gamepad")
    if kw["flights"] < 0:
        raise OrchardNavError(f"--flights: must be ≥ 0 (0: until Esc), got {kw['flights']}")
    conditions = build_config(FlightConditions, None, values["conditions"], FlightConditions(), SERVE_STYLE)
    sim = build_config(SimConfig, None, values["sim"], style=CAMERA_STYLE)
    map_path = kw["map"] if kw["map"] is not None else default_map_path()
    gamepad_map = None
    if pilot == "gamepad" and not kw["calibrate"]:
        if kw["map"] is None and not map_path.exists():
            gamepad_map = GamepadMap()
            typer.echo(f"no gamepad map at {map_path}: the defaults (yaw axis {gamepad_map.yaw_axis}, "
                       f"inverted; take-over button {gamepad_map.takeover_button}); --calibrate makes one")
        else:
            gamepad_map = GamepadMap.load(map_path)
    controller = name = checkpoint = None
    run = kw["controller"]
    if run is not None:
        if not run.exists():
            raise OrchardNavError(f"--controller {run}: no such run folder or .onnx file")
        try:
            controller = load_controller(run)
            name = run.stem if is_onnx_file(run) else model_entry(read_run_config(run).model).controller
        except OrchardNavError as exc:
            raise OrchardNavError(f"--controller: {exc}") from None
        checkpoint = str(run.resolve())
    summaries = fly_session(conditions, sim, pilot, controller, name, checkpoint, record=kw["record"],
                            gamepad_map=gamepad_map, calibrate_to=map_path if kw["calibrate"] else None,
                            seed=kw["seed"], flights=kw["flights"], log=typer.echo)
    typer.echo(json.dumps({"flights": summaries}))
    if kw["record"] is not None:
        typer.echo(f"recorded {len(summaries)} episodes into {kw['record']}")


app.command("fly")(command_with_configs(
    {"conditions": (FlightConditions, SERVE_STYLE), "sim": (SimConfig, CAMERA_STYLE)},
    [
        param("pilot", str, typer.Option("keyboard", help="Who flies besides the policy: keyboard or gamepad "
                                         "(a person), or sim (the simulated pilot, to watch).")),
        param("controller", Path | None, typer.Option(None, help="A trained controller's run folder (or "
                                                       ".onnx file): it flies until the pilot takes over. "
                                                       "None: the pilot flies the whole row.")),
        param("record", Path | None, typer.Option(None, help="Dataset folder every tick is recorded into "
                                                   "(created or appended to; one episode a row).")),
        param("map", Path | None, typer.Option(None, help="The gamepad's axis/button map (YAML; default "
                                                "~/.config/orchardnav/gamepad.yaml).")),
        param("calibrate", bool, typer.Option(False, help="Calibrate the gamepad first (yaw stick to both "
                                              "ends, the buttons) and write its map.")),
        param("seed", int, typer.Option(0, help="Seeds the first row (start offset, gusts) and the simulated "
                                        "pilot; each next row takes the next seed.")),
        param("flights", int, typer.Option(0, help="Rows to fly; 0: until Esc.")),
    ],
    _fly,
    "Fly the drone yourself in a window at 30 Hz: front camera, map, yaw command, who is flying. With "
    "--controller the policy flies and SPACE (or the gamepad's button) takes over and hands back.",
))
