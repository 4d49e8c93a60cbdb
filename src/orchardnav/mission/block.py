"""A whole block flown in the simulator: the learned policy in each lane, the row's end seen by
the camera, a planned headland turn into the next lane (``orchardnav mission fly``).

In a lane the policy steers, seeing every frame, and the simulated pilot watches and takes over
as in the imitation loop (`pilot.step.SharedControl`; each take-over recorded per lane). Once
the plan (GPS) puts the drone within ``camera_window_m`` of the lane's last trunk, the row-end
detector (`models.row_end.RowEndDetector`) watches every frame; when its flag rises the planner takes
control: straight on out of the row at the drone's own offset, the pilot still watching the
lane, then the plan's turn (`mission.plan.exit_path`), by pure pursuit (`mission.follow`),
nobody watching, into the next lane, where the policy takes over again. Should the camera miss
the end, a GPS geofence ``geofence_m`` past the lane's last trunk hands over instead (counted
apart: the drone must not fly into the headland on the policy). A collision ends the mission.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.controller import Controller
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE
from orchardnav.mission.follow import FollowConfig, PathFollower
from orchardnav.mission.plan import BlockPlan, PlanConfig, RowLeg, exit_path, lane_end, plan_block
from orchardnav.pilot.shared_control import PilotConfig, SimulatedPilot
from orchardnav.pilot.step import SharedControl
from orchardnav.progress import progress_bar
from orchardnav.sim.config import SimConfig
from orchardnav.sim.flight import OrchardSim
from orchardnav.world.conditions import FlightConditions
from orchardnav.world.generate import make_orchard
from orchardnav.world.topdown import Track, save_map

AGENT, PILOT, PLANNER = 0, 1, 2
"""Who flew each tick (`BlockResult.flown_by`)."""
EXIT_WATCH_M = 1.0
"""On the planner's way out of a lane the pilot watches until the drone is this far past the
lane's last trunk, m."""


@dataclass(frozen=True)
class BlockConfig:
    """The block, the plan and who flies."""

    conditions: FlightConditions = field(default_factory=lambda: FlightConditions(preset="walnut"))
    """The orchard and the flight (speed, height); ``row`` is the plan's."""
    plan: PlanConfig = field(default_factory=PlanConfig)
    """Lanes, directions, headland."""
    follow: FollowConfig = field(default_factory=FollowConfig)
    """The planner's path following."""
    sim: SimConfig = field(default_factory=SimConfig)
    """The simulated drone and camera."""
    pilot: PilotConfig | None = field(default_factory=PilotConfig)
    """The simulated pilot watching in the lanes; None: nobody watches."""
    geofence_m: float = 3.0
    """The planner takes over this far past the lane's last trunk if the camera has not, m."""
    camera_window_m: float | None = 10.0
    """The camera's row-end flag counts only within this of the lane's last trunk by the plan
    (GPS says the end is near, the camera says where), m; None: the camera alone (GPS-denied)."""
    row_time_factor: float = 3.0
    """A lane times out after this many times its length at the flight's speed."""

    def __post_init__(self) -> None:
        if not (self.geofence_m > 0 and self.row_time_factor > 1):
            raise ValueError(f"need geofence_m > 0 and row_time_factor > 1, got {self}")
        if self.camera_window_m is not None and not self.camera_window_m > 0:
            raise ValueError(f"camera_window_m must be > 0 or None, got {self.camera_window_m}")


@dataclass
class RowRecord:
    """One lane of the mission."""

    lane: int
    direction: int
    outcome: str = "timeout"
    """``complete`` (control passed to the planner at the row's end), ``collision`` or ``timeout``."""
    ended_by: str | None = None
    """``camera`` (the row-end flag) or ``geofence``; None when the lane did not end."""
    end_before_m: float | None = None
    """How far before the lane's last trunk control passed to the planner, m (< 0: past it)."""
    interventions: int = 0
    """The pilot's take-overs in the lane."""
    pilot_ticks: int = 0
    ticks: int = 0
    time_s: float = 0.0
    takeovers: list[dict[str, Any]] = field(default_factory=list)
    """Each take-over in the lane, and a collision while the policy flew (`pilot.step.Takeover.as_dict`:
    time, place, rules, reaction, hand-back; ``x_m`` from the lane's first tick)."""


@dataclass
class TurnRecord:
    """One headland turn."""

    from_lane: int
    to_lane: int
    outcome: str = "timeout"
    """``complete``, ``collision`` or ``timeout``."""
    interventions: int = 0
    """The pilot's take-overs on the way out of the row."""
    time_s: float = 0.0
    takeovers: list[dict[str, Any]] = field(default_factory=list)
    """Those take-overs (`pilot.step.Takeover.as_dict`; ``x_m`` from the turn's first tick)."""


@dataclass
class BlockResult:
    """A flown mission."""

    rows: list[RowRecord]
    turns: list[TurnRecord]
    xy_world: np.ndarray
    """(N, 2) positions, world ENU, m."""
    flown_by: np.ndarray
    """(N,) int8 `AGENT`, `PILOT` or `PLANNER` each tick."""
    time_s: float
    outcome: str
    """``complete`` (every lane and turn), ``collision`` or ``timeout``."""
    rows_planned: int
    """Lanes in the plan."""

    def summary(self) -> dict[str, Any]:
        """Rows completed, interventions per row (in the lane and on the way out of it), time and
        how each row ended (plain numbers)."""
        done = [r for r in self.rows if r.outcome == "complete"]
        flown = [r for r in self.rows if r.ticks]
        taken = sum(r.interventions for r in self.rows) + sum(t.interventions for t in self.turns)
        return {
            "outcome": self.outcome,
            "rows_planned": self.rows_planned,
            "rows_completed": len(done),
            "rows_flown": len(flown),
            "turns_completed": sum(t.outcome == "complete" for t in self.turns),
            "interventions": taken,
            "interventions_per_row": taken / len(flown) if flown else None,
            "pilot_share": (sum(r.pilot_ticks for r in flown) / max(1, sum(r.ticks for r in flown))),
            "ended_by_camera": sum(r.ended_by == "camera" for r in self.rows),
            "ended_by_geofence": sum(r.ended_by == "geofence" for r in self.rows),
            "end_before_m": [r.end_before_m for r in self.rows if r.end_before_m is not None],
            "time_s": self.time_s,
            "rows": [vars(r) for r in self.rows],
            "turns": [vars(t) for t in self.turns],
        }


def _lane_frame_end(sim: OrchardSim, leg: RowLeg) -> float:
    """The lane's last trunk as `RowState.progress` counts in its direction, m."""
    return leg.end_x if leg.direction == 1 else sim.spec.row_length - leg.end_x


def _fly_row(sim: OrchardSim, leg: RowLeg, agent: Controller, detector: Any, pilot: SimulatedPilot | None,
             cfg: BlockConfig, track: list, who: list) -> RowRecord:
    rec = RowRecord(leg.lane, leg.direction)
    sim.enter_lane(leg.lane, leg.direction)
    agent.reset()
    detector.reset()
    control = SharedControl(pilot)  # the pilot watches the policy, as in `fly` (None: nobody)
    control.reset()
    end = _lane_frame_end(sim, leg)
    t0, limit = sim.time, cfg.row_time_factor * (sim.spec.row_length + 10.0) / sim.speed
    while sim.time - t0 < limit:
        obs = {OBS_IMAGE: sim.render(), OBS_STATE: sim.policy_state()}
        row = sim.row_state()
        ended = lane_end(row.progress - end, detector, obs, cfg.camera_window_m, cfg.geofence_m)
        if ended is not None:
            rec.outcome, rec.ended_by, rec.end_before_m = "complete", ended, end - row.progress
            break
        agent_cmd = float(np.clip(agent.select_action(obs), -1.0, 1.0))  # every tick, as in `fly`
        tick = control.step(sim, agent_cmd, row=row, frame=obs[OBS_IMAGE])
        if not math.isfinite(tick.command):
            raise OrchardNavError(f"the controller returned a non-finite command {tick.command}")
        track.append(sim.data.qpos[:2].copy())
        who.append(PILOT if tick.pilot else AGENT)
        rec.ticks += 1
        rec.pilot_ticks += tick.pilot
        sim.step(tick.command)
        if sim.collided:
            rec.outcome = "collision"
            break
    rec.takeovers = [t.as_dict() for t in control.finish(sim)]
    rec.interventions = control.takeovers
    rec.time_s = sim.time - t0
    return rec


def _fly_turn(sim: OrchardSim, path: np.ndarray, row: RowLeg, pilot: SimulatedPilot | None, rec: TurnRecord,
              cfg: BlockConfig, track: list, who: list) -> TurnRecord:
    follower = PathFollower(exit_path(path, sim.data.qpos[:2].copy(), row), cfg.follow)
    length = float(np.sum(np.linalg.norm(np.diff(follower.path, axis=0), axis=1)))
    t0, limit = sim.time, 3.0 * length / sim.speed + 10.0
    # the planner has the drone: the pilot watches it afresh on the way out of the row
    control = SharedControl(pilot)
    control.reset()
    while sim.time - t0 < limit:
        s = sim.drone_state()
        if follower.done(s.pos):
            rec.outcome = "complete"
            break
        in_row = row.direction * (float(s.pos[0]) - row.end_x) < EXIT_WATCH_M
        # on the way out the pilot still watches the lane; past it the planner flies alone
        tick = control.step(sim) if pilot is not None and in_row else None
        flying = tick is not None and tick.pilot
        track.append(s.pos[:2].copy())
        who.append(PILOT if flying else PLANNER)
        yaw_rate = follower.yaw_rate(s.pos, float(s.rpy[2]), sim.speed)
        if flying:
            sim.step(tick.command)  # type: ignore[union-attr]
        else:
            sim.fly(yaw_rate, sim.speed, 0.0, sim.height)
        if sim.collided:
            rec.outcome = "collision"
            break
    rec.takeovers = [t.as_dict() for t in control.finish()]
    rec.interventions = control.takeovers
    rec.time_s = sim.time - t0
    return rec


MISSION_FILE = "mission.json"
"""``OUT/mission.json``: a flown mission's summary (``OUT/mission.png``: its map)."""


def save_mission(result: BlockResult, conditions: FlightConditions, out: Path,
                 doc: dict[str, Any] | None = None) -> Path:
    """``OUT/mission.png`` (the block's map with the track, the pilot's stretches red, × at a
    collision), then ``OUT/mission.json``: ``doc`` and `BlockResult.summary`, written atomically
    and last, so that it marks a finished mission. Returns the JSON's path."""
    end = "x" if result.outcome == "collision" else ""
    save_map(make_orchard(conditions.orchard_options()), out / "mission.png",
             [Track(result.xy_world, result.flown_by == PILOT, end_marker=end)])
    tmp = out / f".{MISSION_FILE}.tmp"
    tmp.write_text(json.dumps({**(doc or {}), **result.summary()}, indent=1))
    tmp.replace(out / MISSION_FILE)
    return out / MISSION_FILE


def fly_block(agent: Controller, detector: Any, cfg: BlockConfig | None = None, seed: int = 0,
              progress: bool = False) -> tuple[BlockResult, BlockPlan]:
    """Fly the whole block of ``cfg.conditions``' orchard by its plan.

    Args:
        agent: the learned controller (any `Controller`), flying the lanes.
        detector: the row-end detector (`models.row_end.RowEndDetector`: ``reset``, ``update``).
        cfg: the block, plan, pilot and camera.
        seed: seeds the start, the gusts and the pilot.
        progress: a progress bar over the lanes.

    Returns:
        The flown mission and its plan.
    """
    cfg = cfg or BlockConfig()
    spec = make_orchard(cfg.conditions.orchard_options())
    plan = plan_block(spec, cfg.plan)
    sim = OrchardSim(spec, cfg.sim)
    try:
        rng = np.random.default_rng(seed)
        first = plan.rows[0]
        sim.reset(first.lane, rng, cfg.conditions.speed, cfg.conditions.height, direction=first.direction)
        pilot = None if cfg.pilot is None else SimulatedPilot(cfg.pilot, seed=seed, ctrl_dt=cfg.sim.ctrl_dt)
        rows: list[RowRecord] = []
        turns: list[TurnRecord] = []
        track: list[np.ndarray] = []
        who: list[int] = []
        outcome = "complete"
        for i in progress_bar(range(len(plan.rows)), desc="lanes", disable=not progress):
            rows.append(_fly_row(sim, plan.rows[i], agent, detector, pilot, cfg, track, who))
            if rows[-1].outcome != "complete":
                outcome = rows[-1].outcome
                break
            if i + 1 < len(plan.rows):
                turn = TurnRecord(plan.rows[i].lane, plan.rows[i + 1].lane)
                turns.append(_fly_turn(sim, plan.turns[i], plan.rows[i], pilot, turn, cfg, track, who))
                if turns[-1].outcome != "complete":
                    outcome = turns[-1].outcome
                    break
        result = BlockResult(rows, turns, np.array(track).reshape(-1, 2), np.array(who, dtype=np.int8),
                             sim.time, outcome, len(plan.rows))
    finally:
        sim.close()
    return result, plan
