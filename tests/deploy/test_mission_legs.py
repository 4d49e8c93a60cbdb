"""The onboard mission's legs: the block's frame, the lanes' ends and the turn's setpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchardnav.deploy.autopilot import POSITION_SETPOINT_MASK, position_setpoint
from orchardnav.deploy.mission import DONE, ROW, TURN, BlockFrame, LegsConfig, MissionLegs
from orchardnav.errors import OrchardNavError
from orchardnav.mission.plan import PlanConfig, plan_block
from orchardnav.world.generate import make_orchard

SPEC = make_orchard(preset="mixed", row_length=12.0)


class Flag:
    """A detector that sees the row's end from the ``at``-th update on."""

    def __init__(self, at: int | None) -> None:
        self.at, self.n = at, 0

    def reset(self) -> None:
        self.n = 0

    def update(self, obs) -> bool:
        self.n += 1
        return self.at is not None and self.n >= self.at


def test_the_block_frame_places_the_plan_in_the_local_frame_and_back():
    frame = BlockFrame(east=10.0, north=-5.0, heading=math.radians(30))
    xy = np.array([[0.0, 0.0], [4.0, 2.0]])
    en = frame.to_local(xy)
    assert en[0] == pytest.approx([10.0, -5.0])
    assert en[1] - en[0] == pytest.approx([4 * math.cos(math.radians(30)) - 2 * math.sin(math.radians(30)),
                                          4 * math.sin(math.radians(30)) + 2 * math.cos(math.radians(30))])
    assert frame.to_block(en) == pytest.approx(xy)


def test_a_lane_ends_by_the_camera_near_its_end_or_by_the_geofence_and_the_turn_leads_round():
    plan = plan_block(SPEC, PlanConfig(lanes=(1, 2)))
    y1, end = SPEC.lane_center_y(1), plan.rows[0].end_x
    legs = MissionLegs(plan, Flag(at=1), cfg=LegsConfig(camera_window_m=5.0))
    assert not legs.watch_row(None, np.array([end - 8.0, y1]))  # far from the end: the camera is not asked
    assert legs.watch_row(None, np.array([end - 4.0, y1])) and legs.phase == TURN
    assert legs.ended_by == ["camera"]
    here = np.array([end - 4.0, y1])
    targets = []
    for _ in range(400):
        t = legs.turn_target(here)
        if t is None:
            break
        east, north, yaw = t
        targets.append((east, north))
        step = np.array([east, north]) - here
        here = here + 0.4 * step / max(np.linalg.norm(step), 1e-9)  # a drone closing on the carrot
    assert legs.phase == ROW and legs.index == 1  # the turn is done: the policy flies lane 2
    assert max(e for e, _ in targets) > plan.x_max + 4.0  # round the end of the tree line
    assert abs(here[1] - SPEC.lane_center_y(2)) < 1.0
    blind = MissionLegs(plan, Flag(at=None), cfg=LegsConfig(geofence_m=3.0))
    blind.phase, blind.index = ROW, 1  # the last lane, flown towards -x
    x_end = plan.rows[1].end_x
    assert not blind.watch_row(None, np.array([x_end - 2.0, SPEC.lane_center_y(2)]))
    assert blind.watch_row(None, np.array([x_end - 3.0, SPEC.lane_center_y(2)])) and blind.phase == DONE
    assert blind.ended_by == ["geofence"]


def test_a_position_setpoint_flies_to_a_point_facing_a_heading():
    sp = position_setpoint(3.0, -2.0, -1.8, 0.5)
    assert (sp.x, sp.y, sp.z, sp.yaw, sp.type_mask) == (3.0, -2.0, -1.8, 0.5, POSITION_SETPOINT_MASK)
    assert POSITION_SETPOINT_MASK & 0b111 == 0 and POSITION_SETPOINT_MASK & (1 << 10) == 0  # x, y, z, yaw
    assert POSITION_SETPOINT_MASK & 0b111111000 == 0b111111000 and POSITION_SETPOINT_MASK & (1 << 11)
    with pytest.raises(OrchardNavError, match="finite"):
        position_setpoint(math.nan, 0.0, -1.8, 0.0)
