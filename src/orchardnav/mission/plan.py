"""A block's flight plan from its row layout, as a GPS planner makes it: the lanes in turn,
flown back and forth, and the headland turn from each lane into the next.

World frame ENU as in ``world.spec``: x along the rows, metres; tree line ``j`` at
y = ``j · row_spacing``, lane ``k`` between lines ``k`` and ``k + 1``. A lane is flown towards
+x (``direction`` 1) or −x (−1). A turn leaves its lane past the block's last trunk, swings
round the end of the tree line between the two lanes on a half circle of half the row spacing,
``headland_m`` past the block's outermost trunk, and comes back into the next lane to
``entry_m`` outside the block's trunks, where the learned policy takes over again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.world.spec import OrchardSpec


@dataclass(frozen=True)
class PlanConfig:
    """How the block is flown."""

    lanes: tuple[int, ...] | None = None
    """Lanes in the order flown; None: every lane of the block, 0 first."""
    first_direction: int = 1
    """The first lane's direction (+1 towards +x); the next ones alternate."""
    headland_m: float = 4.0
    """The turn's half circle is centred this far past the block's outermost trunk, m."""
    entry_m: float = 2.0
    """A turn ends this far outside the block's trunks, inside the next lane, m (where a
    single-row flight starts: ``sim.constants.START_X``)."""
    spacing_m: float = 0.5
    """Distance between a turn's waypoints, m."""

    def __post_init__(self) -> None:
        if self.first_direction not in (1, -1):
            raise ValueError(f"first_direction must be 1 or -1, got {self.first_direction}")
        if not (self.headland_m > 0 and self.entry_m >= 0 and self.spacing_m > 0):
            raise ValueError(f"need headland_m > 0, entry_m >= 0 and spacing_m > 0, got {self}")
        if self.lanes is not None and (not self.lanes or len(set(self.lanes)) != len(self.lanes)):
            raise ValueError(f"lanes must name distinct lanes, got {self.lanes}")


@dataclass(frozen=True)
class RowLeg:
    """A lane flown by the learned policy."""

    lane: int
    direction: int
    """+1 towards +x, −1 towards −x."""
    end_x: float
    """World x of the lane's last trunk in its direction (the row's end a GPS planner knows), m."""


@dataclass(frozen=True)
class BlockPlan:
    """The rows in order and the turn after each but the last."""

    rows: tuple[RowLeg, ...]
    turns: tuple[np.ndarray, ...]
    """(K, 2) world x, y waypoints of the turn from ``rows[i]`` into ``rows[i + 1]``, m."""
    x_min: float
    """World x of the block's first trunk, m."""
    x_max: float
    """World x of the block's last trunk, m."""


def _line_xs(spec: OrchardSpec, line: int) -> np.ndarray:
    return np.array([t.base[0] for t in spec.trees if t.row == line], dtype=np.float64)


def lane_end_x(spec: OrchardSpec, lane: int, direction: int) -> float:
    """World x of lane ``lane``'s last trunk flying in ``direction`` (either bounding line), m."""
    xs = np.concatenate([_line_xs(spec, lane), _line_xs(spec, lane + 1)])
    if not xs.size:
        return spec.row_length if direction == 1 else 0.0
    return float(xs.max() if direction == 1 else xs.min())


def turn_path(y_from: float, y_to: float, x_from: float, x_apex: float, x_to: float, direction: int,
              spacing: float) -> np.ndarray:
    """(K, 2) waypoints: along y_from from x_from to x_apex, a half circle of radius
    |y_to − y_from| / 2 bulging towards ``direction`` into y_to, back along y_to to x_to."""
    radius = abs(y_to - y_from) / 2.0
    y_c = (y_from + y_to) / 2.0
    out_len = abs(x_apex - x_from)
    back_len = abs(x_apex - x_to)
    out = np.linspace(0.0, out_len, max(2, int(math.ceil(out_len / spacing)) + 1))
    legs = [np.c_[x_from + direction * out, np.full(len(out), y_from)]]
    n_arc = max(4, int(math.ceil(math.pi * radius / spacing)) + 1)
    side = math.copysign(1.0, y_from - y_c)
    a = np.linspace(0.0, math.pi, n_arc)[1:]
    legs.append(np.c_[x_apex + direction * radius * np.sin(a), y_c + side * radius * np.cos(a)])
    back = np.linspace(0.0, back_len, max(2, int(math.ceil(back_len / spacing)) + 1))[1:]
    legs.append(np.c_[x_apex - direction * back, np.full(len(back), y_to)])
    return np.concatenate(legs)


def exit_path(turn: np.ndarray, here: np.ndarray, row: RowLeg, clear_m: float = 2.0) -> np.ndarray:
    """The path the planner flies when it takes a lane over at ``here`` (2,) world x, y: on
    straight out of the row, parallel to the lane at the drone's own offset, to ``clear_m`` past
    the lane's last trunk, then the planned ``turn`` from there (it merges with the centre line
    in the open, not between the trees)."""
    here = np.asarray(here, dtype=np.float64)[:2]
    out_x = row.end_x + row.direction * clear_m
    rest = turn[row.direction * (turn[:, 0] - out_x) > 0]
    if row.direction * (here[0] - out_x) >= 0:  # already out of the row
        return np.vstack([here, rest])
    return np.vstack([here, [out_x, here[1]], rest])


def lane_end(past_m: float, detector: Any, obs: Any, window_m: float | None, geofence_m: float) -> str | None:
    """How a lane ends on this frame, ``past_m`` past its last trunk by the plan (< 0: before
    it): ``camera`` when the detector's flag is up (it watches only within ``window_m`` of the
    trunk; None: always), ``geofence`` at ``geofence_m`` past it, else None (the lane goes on)."""
    near = window_m is None or past_m >= -window_m
    if near and detector.update(obs):
        return "camera"
    return "geofence" if past_m >= geofence_m else None


def plan_block(spec: OrchardSpec, cfg: PlanConfig | None = None) -> BlockPlan:
    """The block's plan: each lane of ``cfg.lanes`` flown in alternate directions, and the
    headland turns between them (see the module's docstring)."""
    cfg = cfg or PlanConfig()
    lanes = cfg.lanes if cfg.lanes is not None else tuple(range(spec.n_lanes))
    for lane in lanes:
        spec.lane_center_y(lane)  # names the rows that exist
    xs = np.array([t.base[0] for t in spec.trees], dtype=np.float64)
    if not xs.size:
        raise OrchardNavError("the block has no trees: nothing to plan a mission along")
    x_min, x_max = float(xs.min()), float(xs.max())
    rows, turns = [], []
    direction = cfg.first_direction
    for i, lane in enumerate(lanes):
        rows.append(RowLeg(lane, direction, lane_end_x(spec, lane, direction)))
        if i + 1 < len(lanes):
            edge = x_max if direction == 1 else x_min
            apex = edge + direction * cfg.headland_m
            entry = edge + direction * cfg.entry_m
            turns.append(turn_path(spec.lane_center_y(lane), spec.lane_center_y(lanes[i + 1]), rows[-1].end_x,
                                   apex, entry, direction, cfg.spacing_m))
        direction = -direction
    return BlockPlan(tuple(rows), tuple(turns), x_min, x_max)
