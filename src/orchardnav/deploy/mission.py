"""A whole-block mission onboard: the lanes flown by the policy, each row's end seen by the
camera, and the planner's headland turns sent as MAVLink position setpoints.

The plan (`orchardnav.mission.plan`) is in the block's own frame (ENU, x along the rows from
the first tree of line 0). `BlockFrame` places it in the autopilot's local frame: where that
tree stands (east, north, m from the autopilot's origin) and which way the rows run (their
heading, ENU rad). In the simulator served as a vehicle the two frames are the same. On a field
the block's corner is surveyed (RTK GPS: a few centimetres; plain GPS: 2–5 m, so wider
headlands) and the geofence of the autopilot is set around the block.

`MissionLegs` follows the mission tick by tick: in a lane it watches the camera's row-end flag
once the drone is within ``camera_window_m`` of the lane's last tree by the plan (a geofence
``geofence_m`` past it ends the lane if the camera has not), then leads the drone straight on
out of the row and round the turn (`mission.plan.exit_path`) with a carrot ``lookahead_m``
ahead on the path, as position and heading setpoints, and hands the next lane back to the
policy. After the last lane it is done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from orchardnav.mission.follow import FollowConfig, PathFollower
from orchardnav.mission.plan import BlockPlan, exit_path, lane_end

ROW, TURN, DONE = "row", "turn", "done"
"""`MissionLegs.phase`."""


@dataclass(frozen=True)
class BlockFrame:
    """The block's frame in the autopilot's local ENU frame."""

    east: float = 0.0
    """Local east of the block's origin (line 0's first tree slot), m."""
    north: float = 0.0
    """Local north of the block's origin, m."""
    heading: float = 0.0
    """Direction of the rows (the block's +x), ENU rad anticlockwise from east."""

    def to_local(self, xy: np.ndarray) -> np.ndarray:
        """(…, 2) block x, y → local east, north, m."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([self.east + c * xy[..., 0] - s * xy[..., 1],
                         self.north + s * xy[..., 0] + c * xy[..., 1]], axis=-1)

    def to_block(self, en: np.ndarray) -> np.ndarray:
        """(…, 2) local east, north → block x, y, m."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        en = np.asarray(en, dtype=np.float64)
        de, dn = en[..., 0] - self.east, en[..., 1] - self.north
        return np.stack([c * de + s * dn, -s * de + c * dn], axis=-1)


@dataclass(frozen=True)
class LegsConfig:
    """How the onboard mission hands over."""

    camera_window_m: float | None = 10.0
    """The camera's flag counts within this of the lane's last tree by the plan, m; None: always."""
    geofence_m: float = 3.0
    """A lane ends this far past its last tree if the camera has not ended it, m."""
    lookahead_m: float = 1.5
    """The turn's carrot: this far ahead of the nearest path point, m."""
    reached_m: float = 0.8
    """A turn is done within this of its last waypoint, m."""


class MissionLegs:
    """Which leg of the plan the drone flies, and on a turn the setpoint that leads it round.

    Args:
        plan: the block's plan.
        detector: the row-end detector (``reset()``, ``update(obs) → bool``).
        frame: the block in the autopilot's local frame.
        cfg: hand-over settings.
    """

    def __init__(self, plan: BlockPlan, detector: Any, frame: BlockFrame | None = None,
                 cfg: LegsConfig | None = None) -> None:
        self.plan, self.detector = plan, detector
        self.frame = frame or BlockFrame()
        self.cfg = cfg or LegsConfig()
        self.phase, self.index = ROW, 0
        self.ended_by: list[str] = []
        """How each lane ended: ``camera`` or ``geofence``."""
        self._turn: PathFollower | None = None
        detector.reset()

    def _along(self, xy_block: np.ndarray) -> float:
        """How far past the current lane's last tree the drone is, m (< 0: before it)."""
        row = self.plan.rows[self.index]
        return row.direction * (float(xy_block[0]) - row.end_x)

    def watch_row(self, obs: Any, east_north: np.ndarray) -> bool:
        """A new frame in a lane; True when the lane ends now (the turn, or the mission's end, begins)."""
        if self.phase != ROW:
            return False
        here = self.frame.to_block(east_north)
        ended = lane_end(self._along(here), self.detector, obs, self.cfg.camera_window_m, self.cfg.geofence_m)
        if ended is None:
            return False
        self.ended_by.append(ended)
        if self.index + 1 >= len(self.plan.rows):
            self.phase = DONE
            return True
        path = exit_path(self.plan.turns[self.index], here, self.plan.rows[self.index])
        follow = FollowConfig(lookahead_m=self.cfg.lookahead_m, reached_m=self.cfg.reached_m)
        self._turn, self.phase = PathFollower(path, follow), TURN
        return True

    def turn_target(self, east_north: np.ndarray) -> tuple[float, float, float] | None:
        """On a turn: the carrot (local east, north, m) and the path's heading there (ENU rad);
        None once the turn is done, and the next lane is the policy's."""
        turn = self._turn
        if self.phase != TURN or turn is None:
            return None
        xy = self.frame.to_block(east_north)
        if turn.done(xy):
            self.phase, self.index, self._turn = ROW, self.index + 1, None
            self.detector.reset()
            return None
        j = turn.carrot(xy)
        k = max(j, 1)
        dx, dy = turn.path[k] - turn.path[k - 1]
        east, north = self.frame.to_local(turn.path[j])
        return float(east), float(north), math.atan2(dy, dx) + self.frame.heading
