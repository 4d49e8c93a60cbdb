"""`orchardnav data …`: import, inspect, merge and export flight datasets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import FlagStyle, build_config, command_with_flags, param
from orchardnav.cli.world import FORCE, check_output_file
from orchardnav.data.rosbag import RosbagTopics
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


TOPIC_STYLE = FlagStyle(rename=(
    ("image", "image_topic"), ("pose", "pose_topic"), ("velocity", "velocity_topic"), ("rc", "rc_topic"),
    ("setpoint", "setpoint_topic"), ("height", "height_topic"), ("image_time_offset_s", "image_time_offset"),
))
"""`RosbagTopics`' fields as ``--image-topic``, ``--pose-topic``, …, ``--rc-channel``."""


def _import_rosbag(kw: dict[str, Any], values: dict[str, Any]) -> None:
    from orchardnav.data.rosbag import import_rosbags

    bags, dst = _split_dst(kw["paths"], "import rosbag")
    topics = build_config(RosbagTopics, None, values, style=TOPIC_STYLE)
    n = import_rosbags(bags, dst, topics=topics, append=kw["append"], iteration=kw["iteration"],
                       tags=tuple(kw["tag"] or ()), codec=kw["codec"], progress=kw["progress"])
    typer.echo(f"imported {n} bag(s) into {dst}")


import_app.command("rosbag")(command_with_flags(
    RosbagTopics,
    [
        param("paths", list[Path], typer.Argument(
            ..., help="BAG… DST: ROS 1 .bag files or ROS 2 bag folders, then the dataset directory.")),
        param("append", bool, _APPEND),
        param("iteration", int, typer.Option(0, help="Imitation iteration of every bag.")),
        param("tag", list[str] | None, _TAG),
        param("codec", str | None, typer.Option(
            None, help="Frame codec: jpeg, png or raw (default: keep compressed frames).")),
        param("progress", bool, typer.Option(True, help="Show progress bars.")),
    ],
    _import_rosbag,
    "Import ROS 1/2 bags with MAVROS topics, one episode per bag.",
    TOPIC_STYLE,
))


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
    force: bool = FORCE,
) -> None:
    """Write frames with their command to look at: a PNG contact sheet or an MP4."""
    from orchardnav.data.info import export_frames
    from orchardnav.data.reader import FlightDataset

    check_output_file(out, force, (".png", ".mp4"))
    for name, value, least in (("--width", width, 2), ("--every", every, 1),
                               ("--max-frames", max_frames, 1), ("--columns", columns, 1)):
        if value < least:
            raise OrchardNavError(f"{name}: must be ≥ {least}, got {value}")
    if not fps > 0:
        raise OrchardNavError(f"--fps: must be > 0, got {fps}")
    n = export_frames(FlightDataset(dataset), out, episodes=episode or None, every=every,
                      max_frames=max_frames, width=width, fps=fps, columns=columns)
    typer.echo(f"wrote {n} frame(s) to {out}")
