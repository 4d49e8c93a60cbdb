"""`orchardnav sim …`: fly the simulated quadrotor.

The flight flags come from `world.FlightConditions` and the camera's from `sim.SimConfig`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import FlagStyle, build_config, command_with_configs, param
from orchardnav.deploy.signing import KEY_ENV
from orchardnav.errors import OrchardNavError
from orchardnav.pilot.check_config import StepCheckConfig
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

app = typer.Typer(help="Fly the simulated quadrotor.", no_args_is_help=True)

CONDITION_STYLE = FlagStyle(hidden=frozenset({("preset",)}))
"""Every flight condition is a flag but the preset: ``--presets`` lists them."""
CAMERA_STYLE = FlagStyle(only=("image_width", "image_height", "max_time_s"))
"""The camera size and the time limit of the simulator's settings."""


PRESETS_DEFAULT = "mixed,walnut,almond"
"""`sim expert`'s presets, one row each."""
CHECK_STYLE = FlagStyle(only=("n_seeds", "gusts"),
                        rename=(("n_seeds", "check_seeds"), ("gusts", "check_gusts")))
"""The step-response check's seeds and wind (the rest through its config's defaults)."""


def _expert(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    from orchardnav.eval.evaluate import check_rows
    from orchardnav.pilot.demo import fly_presets

    out = kw["out"]
    if kw["frames"] < 1:  # before flying: a strip needs a frame
        raise OrchardNavError(f"--frames: must be ≥ 1, got {kw['frames']}")
    if out.exists() and not out.is_dir():
        raise OrchardNavError(f"{out}: a file, not a folder (--out is where the frames, maps and "
                              f"summary go)")
    sim = build_config(SimConfig, None, values["sim"], style=CAMERA_STYLE)
    if not kw["check"]:
        given = [f"--check-{k[6:]}" for k, v in values["check"].items() if v is not None]
        if given:
            raise OrchardNavError(f"{given[0]}: for the step-response check; add --check")
    if kw["check"]:
        flown = [f"--{k.replace('_', '-')}" for k, v in values["conditions"].items() if v is not None]
        if flown or kw["presets"] != PRESETS_DEFAULT:
            raise OrchardNavError(f"{(flown or ['--presets'])[0]}: the check flies its own lane, not a "
                                  f"row; leave it out with --check")
        seeds = values["check"]["check_seeds"]
        if seeds is not None and seeds < 1:
            raise OrchardNavError(f"--check-seeds: at least 1, got {seeds}")
        _expert_check(out, build_config(StepCheckConfig, None, values["check"], style=CHECK_STYLE), sim,
                      kw["seed"])
        return
    conditions = build_config(FlightConditions, None, values["conditions"], FlightConditions(row=3),
                              CONDITION_STYLE)
    presets = [p.strip() for p in kw["presets"].split(",") if p.strip()]
    for preset in presets:  # before --out is made: a refusal leaves nothing
        try:
            flown = conditions.replace(preset=preset)
        except (ValueError, OrchardNavError) as exc:
            raise OrchardNavError(f"--presets: {exc}") from exc
        check_rows(flown, [flown.row], "--row")
    summary = fly_presets(out, presets, conditions, seed=kw["seed"], n_frames=kw["frames"], sim_config=sim)
    for name, flight in summary["flights"].items():
        typer.echo(
            f"{name:7s} {flight['outcome']:9s} {flight['distance_m']:6.1f} m in {flight['time_s']:5.1f} s"
            f"  strip: {flight['strip']}  map: {flight['map']}"
        )
    typer.echo(f"summary: {out / 'summary.json'}")


def _expert_check(out: Path, cfg: StepCheckConfig, sim: SimConfig, seed: int) -> None:
    """Fly the step responses; write ``check.json`` (with every trace) and ``step_responses.png``
    drawn from it into ``out``; print the results without the traces as one JSON object."""
    from orchardnav.data.schema import write_json_atomic
    from orchardnav.pilot.check import plot_check, run_check

    result = run_check(cfg, sim_config=sim, seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "check.json", result)
    png = plot_check(out / "check.json", out / "step_responses.png")
    shown = {k: v for k, v in result.items() if k != "traces"}
    shown["json"], shown["png"] = str(out / "check.json"), str(png)
    typer.echo(json.dumps(shown))


app.command("expert")(command_with_configs(
    {"conditions": (FlightConditions, CONDITION_STYLE), "sim": (SimConfig, CAMERA_STYLE),
     "check": (StepCheckConfig, CHECK_STYLE)},
    [
        param("out", Path,
              typer.Option(Path("outputs/expert"), help="Folder for frames, maps and the summary "
                                                        "(--check: check.json, step_responses.png).")),
        param("presets", str,
              typer.Option(PRESETS_DEFAULT, help="Comma-separated presets, one row each.")),
        param("seed", int, typer.Option(0, help="Seeds the flights (start offset, gusts) and the pilot; "
                                        "with --check the first of --check-seeds seeds.")),
        param("frames", int, typer.Option(8, help="Camera frames in each strip.")),
        param("check", bool, typer.Option(False, help="Measure the pilot instead: its step responses to "
                                          "a 30° heading and a 0.5 m lateral step at 0.6, 0.8 and 1.0 m/s "
                                          "in a lane without trees, and the hover's drift; one JSON object "
                                          "and a PNG.")),
    ],
    _expert,
    "The simulated pilot flies one row of each preset (default row 3): frame strips, top-down maps, "
    "a summary. With --check: its step responses, measured.",
))


def _serve(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    import signal

    from orchardnav.deploy.link import check_address
    from orchardnav.deploy.signing import load_key
    from orchardnav.deploy.vehicle import SimVehicle
    from orchardnav.pilot.shared_control import PilotConfig

    check_address(kw["mavlink"], kw["allow_remote"])
    key = None if kw["signing_key"] is None else load_key(kw["signing_key"])
    if kw["pilot"] not in ("simulated", "none"):
        raise OrchardNavError(f"--pilot: 'simulated' or 'none', got {kw['pilot']!r}")
    conditions = build_config(FlightConditions, None, values["conditions"], FlightConditions(),
                              SERVE_STYLE)
    sim = build_config(SimConfig, None, values["sim"], style=CAMERA_STYLE)
    pilot = PilotConfig() if kw["pilot"] == "simulated" else None
    vehicle = SimVehicle(kw["mavlink"], conditions, sim, pilot,
                         seed=kw["seed"], camera_out=kw["camera_out"], in_air=kw["in_air"],
                         log=typer.echo, block=kw["block"], signing_key=key,
                         allow_remote=kw["allow_remote"])
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    camera = f", camera on {vehicle.camera.url}" if vehicle.camera else ""
    length = vehicle.sim.spec.row_length  # the orchard's, the preset's when --row-length is not given
    signed = ", signed" if key is not None else ""
    typer.echo(f"serving a PX4 vehicle on {kw['mavlink']}{signed}{camera}: {conditions.preset} row "
               f"{conditions.row}, {length:g} m")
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
                                           "(udpout: sends to a listening client, as PX4 SITL does); on "
                                           "this machine unless --allow-remote.")),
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
        param("signing_key", Path | None, typer.Option(None, envvar=KEY_ENV, help="MAVLink 2 signing key "
                                                       "file (orchardnav signing make): sign everything, "
                                                       "refuse what is not signed with it, as PX4 does.")),
        param("allow_remote", bool, typer.Option(False, help="Allow a --mavlink address other machines "
                                                 "can reach (not 127.0.0.1); give --signing-key with it.")),
    ],
    _serve,
    "The simulator as a PX4 vehicle over MAVLink, in real time: telemetry, commands, offboard "
    "setpoints, the simulated pilot's take-overs by mode switch, the camera stream.",
))


def _fly(kw: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
    from orchardnav.models.builtin import is_builtin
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
        builtin = is_builtin(run)
        if not (builtin or run.exists()):
            raise OrchardNavError(f"--controller {run}: no such run folder or .onnx file")
        try:
            controller = load_controller(run)
            name = str(run) if builtin else run.stem if is_onnx_file(run) else \
                model_entry(read_run_config(run).model).controller
        except OrchardNavError as exc:
            raise OrchardNavError(f"--controller: {exc}") from None
        checkpoint = str(run) if builtin else str(run.resolve())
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
