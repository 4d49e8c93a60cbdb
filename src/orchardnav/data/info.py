"""Summaries of a flight dataset and pictures of it: counts, a command histogram, a contact
sheet (PNG) or a video (MP4) of its frames."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from orchardnav.data.reader import FlightDataset
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT


def summarize(ds: FlightDataset, bins: int = 10) -> dict[str, Any]:
    """Counts of a dataset.

    Returns:
        ``episodes``, ``complete_episodes``, ``ticks``, ``pilot_ticks``, ``agent_ticks``,
        ``iterations`` (iteration → ticks), ``pilot_iterations`` (iteration → pilot ticks),
        ``sources`` (source → episodes), ``tags`` (tag → episodes), ``duration_s``,
        ``image_sizes`` ("W×H" → ticks), ``command_histogram`` (``edges`` over [-1, 1]
        with values outside put in the end bins, and ``counts``).
    """
    df = ds.ticks()
    iterations = df.groupby("iteration").size()
    pilot = df[df["controlled_by"] == PILOT]
    pilot_it = pilot.groupby("iteration").size()
    sources: dict[str, int] = {}
    tags: dict[str, int] = {}
    duration = 0.0
    for e in ds.episodes:
        sources[e.meta.source] = sources.get(e.meta.source, 0) + 1
        for t in e.meta.tags:
            tags[t] = tags.get(t, 0) + 1
    for _, g in df.groupby("episode"):
        duration += float(g["timestamp"].iloc[-1] - g["timestamp"].iloc[0])
    sizes = (df["frame_width"].astype(str) + "x" + df["frame_height"].astype(str)).value_counts()
    edges = np.linspace(-1.0, 1.0, bins + 1)
    counts, _ = np.histogram(np.clip(df["command"].to_numpy(), -1.0, 1.0), bins=edges)
    return {
        "path": str(ds.root),
        "format_version": ds.header["version"],
        "episodes": len(ds.episodes),
        "complete_episodes": sum(e.complete for e in ds.episodes),
        "ticks": int(len(df)),
        "pilot_ticks": int(len(pilot)),
        "agent_ticks": int((df["controlled_by"] == AGENT).sum()),
        "iterations": {str(int(k)): int(v) for k, v in iterations.items()},
        "pilot_iterations": {str(int(k)): int(v) for k, v in pilot_it.items()},
        "sources": sources,
        "tags": tags,
        "duration_s": round(duration, 3),
        "image_sizes": {str(k): int(v) for k, v in sizes.items()},
        "command_histogram": {"edges": [round(float(x), 4) for x in edges],
                              "counts": [int(c) for c in counts]},
    }


def format_summary(summary: dict[str, Any], width: int = 40) -> str:
    """The summary as text, with a bar chart of the command histogram."""
    lines = [
        f"dataset        {summary['path']} (format v{summary['format_version']})",
        f"episodes       {summary['episodes']} ({summary['complete_episodes']} complete)",
        f"ticks          {summary['ticks']} ({summary['pilot_ticks']} pilot, "
        f"{summary['agent_ticks']} agent), {summary['duration_s']:.1f} s",
        "iterations     " + (", ".join(
            f"{k}: {v} ticks ({summary['pilot_iterations'].get(k, 0)} pilot)"
            for k, v in summary["iterations"].items()) or "none"),
        "sources        " + (", ".join(f"{k}: {v}" for k, v in summary["sources"].items())
                             or "none"),
        "tags           " + (", ".join(f"{k}: {v}" for k, v in summary["tags"].items())
                             or "none"),
        "image sizes    " + (", ".join(f"{k}: {v}" for k, v in summary["image_sizes"].items())
                             or "none"),
        "command (normalised yaw rate, + = left):",
    ]
    h = summary["command_histogram"]
    top = max(h["counts"]) if h["counts"] and max(h["counts"]) > 0 else 1
    for lo, hi, c in zip(h["edges"][:-1], h["edges"][1:], h["counts"], strict=True):
        bar = "#" * int(round(width * c / top))
        lines.append(f"  [{lo:+.1f}, {hi:+.1f})  {c:7d}  {bar}")
    return "\n".join(lines)


def pick_frames(
    ds: FlightDataset,
    episodes: Sequence[int] | None,
    every: int,
    max_frames: int,
) -> list[tuple[int, int]]:
    """Every ``every``-th tick of the episodes (default all), at most ``max_frames``."""
    if every < 1 or max_frames < 1:
        raise OrchardNavError(f"every and max_frames must be ≥ 1, got {every}, {max_frames}")
    ids = ds.episode_ids if not episodes else [ds.episode(e).id for e in episodes]
    picks = [(e, i) for e in ids for i in range(0, ds.episode(e).n_ticks, every)]
    if not picks:
        raise OrchardNavError(f"{ds.root}: no frames to export")
    if len(picks) > max_frames:
        keep = np.linspace(0, len(picks) - 1, max_frames).round().astype(int)
        picks = [picks[k] for k in keep]
    return picks


def _tile(ds: FlightDataset, eid: int, i: int, width: int) -> Image.Image:
    img = Image.fromarray(ds.image(eid, i))
    h = max(1, round(img.height * width / img.width))
    img = img.resize((width, h), Image.Resampling.BILINEAR)
    row = ds.episode_ticks(eid).iloc[i]
    draw = ImageDraw.Draw(img)
    label = f"ep {eid} #{i} {row['controlled_by']} {row['command']:+.2f}"
    draw.rectangle((0, 0, width, 12), fill=(0, 0, 0))
    draw.text((2, 0), label, fill=(255, 255, 255))
    # The command as a bar from the centre: left of centre = turn left.
    cx, y = width // 2, h - 6
    x = cx - int(round(float(np.clip(row["command"], -1, 1)) * (width // 2 - 2)))
    colour = (255, 160, 0) if row["controlled_by"] == PILOT else (0, 200, 255)
    draw.rectangle((min(cx, x), y, max(cx, x), h - 1), fill=colour)
    return img


def export_frames(
    ds: FlightDataset,
    out: str | Path,
    episodes: Sequence[int] | None = None,
    every: int = 1,
    max_frames: int = 64,
    width: int = 320,
    fps: float = 30.0,
    columns: int = 8,
) -> int:
    """Write frames to look at: a contact sheet (``.png``) or a video (``.mp4``).

    Each frame is labelled with its episode, tick, who flew and the command, and carries a
    bar for the command (orange: pilot, blue: agent).

    Returns:
        The number of frames written.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".mp4"):
        raise OrchardNavError(f"{out}: export to a .png contact sheet or an .mp4 video")
    if not out.parent.is_dir():
        raise OrchardNavError(f"{out.parent}: no such directory")
    if width < 2:
        raise OrchardNavError(f"width must be ≥ 2 px, got {width}")
    if columns < 1:
        raise OrchardNavError(f"columns must be ≥ 1, got {columns}")
    if not fps > 0:
        raise OrchardNavError(f"fps must be > 0, got {fps}")
    width -= width % 2  # even sizes for the video encoder
    picks = pick_frames(ds, episodes, every, max_frames)
    if suffix == ".png":
        tiles = [_tile(ds, e, i, width) for e, i in picks]
        th = max(t.height for t in tiles)
        cols = min(columns, len(tiles))
        rows = -(-len(tiles) // cols)
        sheet = Image.new("RGB", (cols * width, rows * th))
        for k, t in enumerate(tiles):
            sheet.paste(t, ((k % cols) * width, (k // cols) * th))
        sheet.save(out)
        return len(tiles)
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (the encoder imageio needs for MP4)
    except ImportError as exc:
        raise OrchardNavError(f"MP4 export needs imageio-ffmpeg ({exc})") from exc
    first = _tile(ds, *picks[0], width)
    h = first.height - first.height % 2
    with iio.get_writer(out, fps=fps, codec="libx264", macro_block_size=1,
                        quality=7) as writer:
        for k, (e, i) in enumerate(picks):
            t = first if k == 0 else _tile(ds, e, i, width)
            arr = np.asarray(t.resize((width, h)) if t.size != (width, h) else t)
            writer.append_data(arr[:h])
    return len(picks)
