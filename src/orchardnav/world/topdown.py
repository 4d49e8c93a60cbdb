"""Top-down maps of an orchard, with flown trajectories drawn over them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

from orchardnav.world.spec import OrchardSpec  # noqa: E402

AGENT_COLOR = "tab:blue"
PILOT_COLOR = "tab:red"


@dataclass(frozen=True)
class Track:
    """A flown path for the map.

    Attributes:
        xy_world: (N, 2) positions in world ENU, m.
        pilot: (N,) True where the pilot was in control (drawn red).
        label: legend text.
        end_marker: drawn at the last point: ``"x"`` for a collision, ``""`` for none.
    """

    xy_world: np.ndarray
    pilot: np.ndarray
    label: str = ""
    end_marker: str = ""


def _segments(pilot: np.ndarray) -> list[tuple[int, int, bool]]:
    """Runs of equal ``pilot`` as (start, stop_inclusive, is_pilot)."""
    runs, start = [], 0
    for i in range(1, len(pilot) + 1):
        if i == len(pilot) or pilot[i] != pilot[start]:
            runs.append((start, min(i, len(pilot) - 1), bool(pilot[start])))
            start = i
    return runs


def draw_map(
    spec: OrchardSpec,
    tracks: Sequence[Track] = (),
    lanes: Sequence[int] | None = None,
    ax: plt.Axes | None = None,
    flight_height: float = 1.8,
) -> plt.Figure:
    """Draw trees (canopy footprints, trunks, protruding branches) and ``tracks``.

    Args:
        spec: the orchard.
        tracks: flown paths; agent segments in blue, pilot segments in red.
        lanes: if given, the view is cropped to these flight rows.
        ax: axes to draw into; a new figure when None.
        flight_height: branches are drawn when they reach within 0.6 m of this height, m.
    """
    if ax is None:
        width = min(16.0, max(6.0, spec.row_length / 8.0))
        fig, ax = plt.subplots(figsize=(width, 4.5 if lanes else 6.0))
    else:
        fig = ax.figure
    ax.set_facecolor(spec.ground.soil_rgb)
    for row in range(spec.n_tree_rows):
        y = row * spec.row_spacing
        ax.axhspan(
            y - spec.ground.grass_strip_width / 2,
            y + spec.ground.grass_strip_width / 2,
            color=spec.ground.grass_rgb,
            lw=0,
            zorder=0,
        )
    for tree in spec.trees:
        for c in tree.canopies:
            ax.add_patch(
                Ellipse(
                    c.center[:2], 2 * c.radii[0], 2 * c.radii[1], color=c.rgba[:3], alpha=0.85, lw=0, zorder=1
                )
            )
        for b in tree.branches:
            if b.protruding or abs(b.end[2] - flight_height) < 0.6:
                ax.plot(
                    [b.start[0], b.end[0]], [b.start[1], b.end[1]], color=tree.bark_rgba[:3], lw=1.5, zorder=2
                )
        ax.add_patch(plt.Circle(tree.base, max(tree.trunk_radius, 0.08), color=tree.bark_rgba[:3], zorder=3))
    for track in tracks:
        xy = np.asarray(track.xy_world)
        if len(xy) == 0:
            continue
        pilot = np.asarray(track.pilot, dtype=bool)
        for start, stop, is_pilot in _segments(pilot):
            seg = xy[start : stop + 1]
            ax.plot(seg[:, 0], seg[:, 1], color=PILOT_COLOR if is_pilot else AGENT_COLOR, lw=2.0, zorder=4)
        if track.end_marker:
            ax.plot(xy[-1, 0], xy[-1, 1], marker=track.end_marker, color="k", ms=9, mew=2, zorder=5)
    if lanes:
        ys = [(k + 0.5) * spec.row_spacing for k in lanes]
        ax.set_ylim(min(ys) - spec.row_spacing, max(ys) + spec.row_spacing)
    else:
        ax.set_ylim(-spec.row_spacing * 0.7, (spec.n_tree_rows - 0.3) * spec.row_spacing)
    lo, hi = -4.0, spec.row_length + 4.0
    for track in tracks:  # a headland turn lies past the row's end
        xs = np.asarray(track.xy_world)[:, 0] if len(track.xy_world) else np.zeros(0)
        if xs.size:
            lo, hi = min(lo, float(xs.min()) - 1.0), max(hi, float(xs.max()) + 1.0)
    ax.set_xlim(lo, hi)
    ax.set_aspect("equal")
    ax.set_xlabel("x along the row (m)")
    ax.set_ylabel("y (m)")
    handles = [
        plt.Line2D([], [], color=AGENT_COLOR, lw=2, label="agent"),
        plt.Line2D([], [], color=PILOT_COLOR, lw=2, label="pilot"),
    ]
    if tracks:
        ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title(
        f"{spec.preset} orchard, {spec.season}, {spec.time_of_day}, {spec.weather} (orchard seed {spec.seed})"
    )
    return fig


def save_map(
    spec: OrchardSpec, path: str | Path, tracks: Sequence[Track] = (), lanes: Sequence[int] | None = None
) -> Path:
    """Draw a map and save it as PNG; returns the path."""
    fig = draw_map(spec, tracks, lanes)
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
