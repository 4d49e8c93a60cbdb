"""`orchardnav data …`: import, inspect, merge and export flight datasets."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from orchardnav.errors import OrchardNavError

app = typer.Typer(help="Flight datasets: import, inspect, merge, export.", no_args_is_help=True)
import_app = typer.Typer(help="Import real flight logs into a dataset.", no_args_is_help=True)
app.add_typer(import_app, name="import")

_APPEND = typer.Option(False, "--append", help="Add to an existing dataset at DST.")
_TAG = typer.Option(None, "--tag", help="Tag every imported episode (repeatable).")


def _split_dst(paths: list[Path], what: str) -> tuple[list[Path], Path]:
    if len(paths) < 2:
        raise OrchardNavError(f"{what}: give one or more sources and then DST")
    return paths[:-1], paths[-1]


@import_app.command("neptune")
def import_neptune_cmd(
    src: Path = typer.Argument(..., help="A flight folder (color/*.png + states.csv) or a "
                                         "folder of them."),
    dst: Path = typer.Argument(..., help="Dataset directory to create."),
    append: bool = _APPEND,
    iteration: int | None = typer.Option(
        None, help="Imitation iteration of every flight (default: from an iterN folder, "
                   "else 0)."),
    tag: list[str] | None = _TAG,
    codec: str | None = typer.Option(
        None, help="Frame codec: jpeg, png or raw (default: keep the source files)."),
    progress: bool = typer.Option(True, help="Show progress bars."),
) -> None:
    """Import the authors' extracted flights (their command sign converted to ours)."""
    from orchardnav.data.neptune import import_neptune

    n = import_neptune(src, dst, append=append, iteration=iteration, tags=tuple(tag or ()),
                       codec=codec, progress=progress)
    typer.echo(f"imported {n} flight(s) into {dst}")


@import_app.command("rosbag")
def import_rosbag_cmd(
    paths: list[Path] = typer.Argument(..., help="BAG… DST: ROS 1 .bag files or ROS 2 bag "
                                                 "folders, then the dataset directory."),
    append: bool = _APPEND,
    iteration: int = typer.Option(0, help="Imitation iteration of every bag."),
    tag: list[str] | None = _TAG,
    image_topic: str = typer.Option("/d435i/color/image_raw/compressed",
                                    help="Camera topic (CompressedImage or Image)."),
    pose_topic: str = typer.Option("/mavros/local_position/pose", help="PoseStamped topic."),
    velocity_topic: str = typer.Option("/mavros/local_position/velocity_body",
                                       help="Body-frame TwistStamped topic."),
    rc_topic: str = typer.Option("/mavros/rc/in", help="RCIn topic."),
    setpoint_topic: str = typer.Option("/mavros/setpoint_raw/local",
                                       help="PositionTarget topic (yaw_rate)."),
    height_topic: str | None = typer.Option(
        None, help="Height topic (Range or Float64); default: the pose's z."),
    rc_channel: int = typer.Option(7, help="RC channel of the agent/pilot switch, 1-based."),
    rc_agent_above_us: int = typer.Option(1500, help="Agent in control above this, µs."),
    image_time_offset: float = typer.Option(0.0, help="Added to camera stamps, s."),
    codec: str | None = typer.Option(
        None, help="Frame codec: jpeg, png or raw (default: keep compressed frames)."),
    progress: bool = typer.Option(True, help="Show progress bars."),
) -> None:
    """Import ROS 1/2 bags with MAVROS topics, one episode per bag."""
    from orchardnav.data.rosbag import RosbagTopics, import_rosbags

    bags, dst = _split_dst(paths, "import rosbag")
    try:
        topics = RosbagTopics(
            image=image_topic, pose=pose_topic, velocity=velocity_topic, rc=rc_topic,
            setpoint=setpoint_topic, height=height_topic, rc_channel=rc_channel,
            rc_agent_above_us=rc_agent_above_us, image_time_offset_s=image_time_offset)
    except ValueError as exc:
        raise OrchardNavError(str(exc)) from exc
    n = import_rosbags(bags, dst, topics=topics, append=append, iteration=iteration,
                       tags=tuple(tag or ()), codec=codec, progress=progress)
    typer.echo(f"imported {n} bag(s) into {dst}")


@app.command("info")
def info_cmd(
    dataset: Path = typer.Argument(..., help="Dataset directory."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Counts: episodes, ticks, pilot ticks, ticks per iteration, command histogram."""
    from orchardnav.data.info import format_summary, summarize
    from orchardnav.data.reader import FlightDataset

    summary = summarize(FlightDataset(dataset))
    typer.echo(json.dumps(summary) if as_json else format_summary(summary))


@app.command("merge")
def merge_cmd(
    paths: list[Path] = typer.Argument(..., help="SRC… DST: datasets, then the new one."),
    append: bool = _APPEND,
) -> None:
    """Merge datasets into one (episodes renumbered; sources untouched)."""
    from orchardnav.data.staging import merge_datasets

    sources, dst = _split_dst(paths, "merge")
    n = merge_datasets(sources, dst, append=append)
    typer.echo(f"merged {n} episode(s) into {dst}")


@app.command("export-frames")
def export_frames_cmd(
    dataset: Path = typer.Argument(..., help="Dataset directory."),
    out: Path = typer.Argument(..., help="A .png (contact sheet) or .mp4 (video) file."),
    episode: list[int] | None = typer.Option(None, "--episode", help="Episode id "
                                                                     "(repeatable; default all)."),
    every: int = typer.Option(1, help="Take every N-th tick."),
    max_frames: int = typer.Option(64, help="At most this many frames, spread evenly."),
    width: int = typer.Option(320, help="Frame width in the output, px."),
    fps: float = typer.Option(30.0, help="Video frame rate, Hz."),
    columns: int = typer.Option(8, help="Contact sheet columns."),
) -> None:
    """Write frames with their command to look at: a PNG contact sheet or an MP4."""
    from orchardnav.data.info import export_frames
    from orchardnav.data.reader import FlightDataset

    n = export_frames(FlightDataset(dataset), out, episodes=episode or None, every=every,
                      max_frames=max_frames, width=width, fps=fps, columns=columns)
    typer.echo(f"wrote {n} frame(s) to {out}")
