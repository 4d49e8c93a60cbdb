"""`orchardnav fly`: the onboard loop (`orchardnav.deploy.onboard`) on a drone or on `sim serve`."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import typer

from orchardnav.deploy.signing import KEY_ENV
from orchardnav.errors import OrchardNavError


def fly(
    connect: str = typer.Option("udpin://127.0.0.1:14540", help="The autopilot's MAVLink address "
                                "(udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, "
                                "serial:///dev/ttyX:BAUD); on this machine unless --allow-remote."),
    signing_key: Path | None = typer.Option(None, envvar=KEY_ENV, help="MAVLink 2 signing key file "
                                            "(orchardnav signing make): sign everything, accept only what "
                                            "is signed with it."),
    allow_remote: bool = typer.Option(False, help="Allow a --connect address other machines can reach "
                                      "(not 127.0.0.1); give --signing-key with it."),
    camera: str = typer.Option(..., help="The camera: orchardnav://HOST:PORT (the simulator), a V4L2 "
                               "device (0, /dev/video0), a GStreamer pipeline, an rtsp/udp/http URL, "
                               "realsense[:SERIAL], or a video file."),
    controller: Path = typer.Option(..., help="A trained controller's run folder or an exported .onnx file."),
    record: Path | None = typer.Option(None, help="Dataset folder every tick is recorded into "
                                       "(created or appended to)."),
    autopilot: str = typer.Option("px4", help="px4 or ardupilot."),
    speed: float = typer.Option(0.6, help="Forward speed while the policy flies, m/s (0–3)."),
    height: float | None = typer.Option(None, help="Height to hold, m above the autopilot's origin "
                                        "(default: where the policy takes over, each hand-over)."),
    min_height: float = typer.Option(1.0, help="The policy takes over only at or above this height, m: "
                                     "the loop asks for OFFBOARD/GUIDED only in the air above it, and "
                                     "hands the mode back when it is entered lower."),
    rc_channel: int | None = typer.Option(None, help="RC channel of the pilot's AI-mode switch (above "
                                          "1500 µs: the policy may fly); default: the mode alone."),
    engage: bool = typer.Option(True, help="Ask for OFFBOARD/GUIDED after 1.5 s of streaming, once the "
                                "vehicle is in the air above --min-height, if the loop saw it on the "
                                "ground first (--no-engage: the pilot switches)."),
    arm: bool = typer.Option(False, help="Arm and take off to --height (default 1.8 m) first (the "
                             "simulator; a pilot takes a real drone off)."),
    max_time: float | None = typer.Option(None, help="Stop after this long, s (default: Ctrl-C)."),
    iteration: int = typer.Option(0, help="Imitation iteration the recorded flight belongs to "
                                  "(train policy --max-iteration selects by it)."),
    device: str = typer.Option("cpu", help="Where a torch controller runs: cpu, cuda, auto."),
    monitor: Path | None = typer.Option(None, help="A risk monitor (orchardnav monitor fit's OUT/monitor): "
                                                   "warns the ground station (STATUSTEXT) when it alarms."),
    hold_risk: float | None = typer.Option(None, help="With --monitor: at or above this score the drone "
                                           "holds position until the pilot takes over or the score drops "
                                           "(a second threshold; default: never)."),
    mission: Path | None = typer.Option(None, help="Fly a whole block: its layout, an orchard JSON "
                                        "(orchardnav world make); needs --row-end (docs/mission.md)."),
    row_end: Path | None = typer.Option(None, "--row-end", help="The row-end detector of a mission "
                                        "(orchardnav mission row-end's OUT/detector)."),
    lanes: str | None = typer.Option(None, help="A mission's lanes in the order flown (default: all)."),
    block_origin: str = typer.Option("0,0", help="A mission's block origin (line 0's first tree slot) "
                                     "in the autopilot's local frame: EAST,NORTH m."),
    block_heading: float = typer.Option(0.0, help="A mission's row direction, degrees anticlockwise "
                                        "from east."),
    camera_window: float = typer.Option(10.0, help="A mission's camera row-end flag counts within this "
                                        "of the row's end by the plan, m."),
) -> None:
    """Fly a trained controller over MAVLink: camera and telemetry in, yaw-rate setpoints out at
    30 Hz, the pilot's take-overs followed, every tick recorded with --record. Ctrl-C stops cleanly
    and hands the vehicle back (PX4 POSCTL, ArduPilot LOITER)."""
    from orchardnav.data.recorder import Recorder
    from orchardnav.data.schema import EpisodeMeta
    from orchardnav.deploy.autopilot import get_autopilot
    from orchardnav.deploy.camera import open_camera
    from orchardnav.deploy.link import MavLink, check_address
    from orchardnav.deploy.onboard import OnboardLoop
    from orchardnav.deploy.onboard_config import OnboardConfig, summary_dict
    from orchardnav.deploy.signing import load_key
    from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
    from orchardnav.models.registry import load_controller
    from orchardnav.train.trainer import resolve_device

    ap = get_autopilot(autopilot)
    if iteration < 0:
        raise OrchardNavError(f"--iteration must be ≥ 0, got {iteration}")
    check_address(connect, allow_remote)
    key = None if signing_key is None else load_key(signing_key)
    if hold_risk is not None and monitor is None:
        raise OrchardNavError("--hold-risk is a risk monitor's second threshold: give --monitor too")
    cfg = OnboardConfig(speed=speed, height=height, min_height=min_height, engage=engage, arm=arm,
                        rc_channel=rc_channel, max_time_s=max_time, hold_risk=hold_risk)
    from orchardnav.models.builtin import is_builtin

    if not (is_builtin(controller) or controller.exists()):
        raise OrchardNavError(f"--controller {controller}: no such run folder or .onnx file")
    policy = load_controller(controller, device=str(resolve_device(device)))
    risk = None
    if monitor is not None:
        from orchardnav.models.monitor import load_monitor

        risk = load_monitor(monitor)
    legs = None
    if mission is not None or row_end is not None:
        legs = _mission_legs(mission, row_end, lanes, block_origin, block_heading, camera_window)
    cam = open_camera(camera)
    link = MavLink(connect, source_system=1, source_component=191, peer_component=1, signing_key=key,
                   allow_remote=allow_remote)
    recorder = None
    try:
        loop = OnboardLoop(link, cam, policy, ap, cfg, log=typer.echo, monitor=risk, mission=legs)
        loop.connect()
        frame = cam.latest()
        assert frame is not None
        policy.select_action({OBS_IMAGE: frame[0], OBS_STATE: np.zeros(STATE_DIM, np.float32)})
        if risk is not None:  # warm up too, before the watchdog times it
            risk.score({OBS_IMAGE: frame[0], OBS_STATE: np.zeros(STATE_DIM, np.float32)})
        if record is not None:
            recorder = Recorder(record)
            loop.recorder = recorder
            ref = str(controller) if is_builtin(controller) else str(controller.resolve())
            loop.meta = EpisodeMeta(source="mavlink", controller=str(controller.name), iteration=iteration,
                                    checkpoint=ref,
                                    tags=(f"autopilot:{ap.name}",),
                                    config={"connect": connect, "camera": camera, "speed": speed,
                                            "rc_channel": rc_channel})
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: loop.stop())
        signed = ", signed" if key is not None else ""
        typer.echo(f"flying {controller} on {connect} ({ap.name}{signed}), camera {camera}")
        summary = loop.run()
    finally:
        if recorder is not None:
            recorder.close()
        cam.close()
        link.close()
    typer.echo(json.dumps(summary_dict(summary)))
    if record is not None:
        typer.echo(f"recorded {summary.recorded} ticks into {record}")


def _mission_legs(block: Path | None, row_end: Path | None, lanes: str | None, origin: str,
                  heading_deg: float, camera_window: float):
    """The onboard mission of ``--mission`` and ``--row-end`` (both or neither)."""
    import math

    from orchardnav.cli.flags import ints
    from orchardnav.deploy.mission import BlockFrame, LegsConfig, MissionLegs
    from orchardnav.mission.plan import PlanConfig, plan_block
    from orchardnav.models.row_end import load_row_end
    from orchardnav.world.spec import OrchardSpec

    if block is None or row_end is None:
        raise OrchardNavError("a mission needs both --mission BLOCK.json and --row-end DETECTOR")
    try:
        east, north = (float(v) for v in origin.split(","))
    except ValueError:
        raise OrchardNavError(f"--block-origin: expected EAST,NORTH in metres, got {origin!r}") from None
    spec = OrchardSpec.load(block)
    plan = plan_block(spec, PlanConfig(lanes=None if lanes is None else tuple(ints(lanes, "--lanes"))))
    frame = BlockFrame(east, north, math.radians(heading_deg))
    return MissionLegs(plan, load_row_end(row_end), frame, LegsConfig(camera_window_m=camera_window))
