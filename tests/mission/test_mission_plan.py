"""The block's plan and the pure pursuit along its turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.mission.follow import PathFollower
from orchardnav.mission.plan import PlanConfig, lane_end_x, plan_block, turn_path
from orchardnav.world.generate import make_orchard

SPEC = make_orchard(preset="walnut", row_length=30.0)


def test_the_plan_flies_every_lane_back_and_forth_and_turns_clear_of_the_trees():
    plan = plan_block(SPEC)
    assert [r.lane for r in plan.rows] == list(range(SPEC.n_lanes))
    assert [r.direction for r in plan.rows] == [1 if k % 2 == 0 else -1 for k in range(SPEC.n_lanes)]
    assert len(plan.turns) == SPEC.n_lanes - 1
    trunks = np.array([t.base[:2] for t in SPEC.trees])
    for k, (row, turn) in enumerate(zip(plan.rows, plan.turns, strict=False)):
        assert row.end_x == lane_end_x(SPEC, row.lane, row.direction)
        y_from, y_to = SPEC.lane_center_y(k), SPEC.lane_center_y(k + 1)
        assert turn[0, 1] == pytest.approx(y_from) and turn[-1, 1] == pytest.approx(y_to)
        edge = plan.x_max if row.direction == 1 else plan.x_min
        assert turn[-1, 0] == pytest.approx(edge + row.direction * 2.0)  # back 2 m outside the trunks
        apex = turn[np.argmax(row.direction * turn[:, 0])]
        assert row.direction * (apex[0] - edge) == pytest.approx(4.0 + SPEC.row_spacing / 2, abs=0.05)
        gaps = np.linalg.norm(np.diff(turn, axis=0), axis=1)
        assert gaps.max() <= 0.51
        # past the block's outermost trunk the turn keeps half a row spacing from every trunk
        outside = row.direction * (turn[:, 0] - edge) > 0
        near = np.min(np.linalg.norm(turn[outside, None, :] - trunks[None], axis=2))
        assert near >= min(2.0, SPEC.row_spacing / 2) - 1e-6


def test_a_plan_of_chosen_lanes_and_bad_plans():
    plan = plan_block(SPEC, PlanConfig(lanes=(3, 2), first_direction=-1))
    assert [(r.lane, r.direction) for r in plan.rows] == [(3, -1), (2, 1)]
    with pytest.raises(OrchardNavError, match="does not exist"):
        plan_block(SPEC, PlanConfig(lanes=(99,)))
    with pytest.raises(ValueError, match="distinct"):
        PlanConfig(lanes=(1, 1))


def test_pure_pursuit_steers_onto_the_path_and_round_the_turn():
    path = turn_path(0.0, 6.0, 0.0, 5.0, 3.0, 1, 0.5)
    follower = PathFollower(path)
    xy, yaw, v, dt = np.array([0.0, -0.5]), 0.0, 0.6, 1 / 30
    worst = 0.0
    for _ in range(3000):
        if follower.done(xy):
            break
        rate = follower.yaw_rate(xy, yaw, v)
        assert abs(rate) <= math.radians(45.0) + 1e-9
        yaw += rate * dt
        xy = xy + v * dt * np.array([math.cos(yaw), math.sin(yaw)])
        worst = max(worst, float(np.min(np.linalg.norm(path - xy, axis=1))))
    assert follower.done(xy) and worst < 0.6  # it reached the end, never far off the path
    assert abs(math.atan2(math.sin(yaw - math.pi), math.cos(yaw - math.pi))) < math.radians(20)  # turned
    with pytest.raises(ValueError, match="waypoints"):
        PathFollower(np.zeros((1, 2)))


def test_the_planner_leaves_a_lane_straight_on_at_the_drones_offset():
    from orchardnav.mission.plan import exit_path

    plan = plan_block(SPEC, PlanConfig(lanes=(1, 2)))
    row, turn = plan.rows[0], plan.turns[0]
    y = SPEC.lane_center_y(1) + 0.7  # off the centre line, 5 m before the last trunk
    path = exit_path(turn, np.array([row.end_x - 5.0, y]), row)
    assert path[1] == pytest.approx([row.end_x + 2.0, y])  # straight on, out of the row, at its offset
    assert np.all(path[2:, 0] > row.end_x + 2.0)  # the rest of the turn lies in the open
    out = exit_path(turn, np.array([row.end_x + 3.0, y]), row)  # already out: straight onto the turn
    assert out[0] == pytest.approx([row.end_x + 3.0, y]) and np.all(out[1:, 0] > row.end_x + 2.0)


def test_a_path_is_done_at_its_end_or_past_it_never_circled():
    from orchardnav.mission.follow import path_done

    path = np.array([[0.0, 0.0], [5.0, 0.0]])
    assert path_done(path, np.array([4.8, 0.1]), 0.5)
    assert path_done(path, np.array([5.6, 1.2]), 0.5)  # missed it by 1.2 m, but past it: done
    assert not path_done(path, np.array([4.0, 1.2]), 0.5)  # not there yet
    assert not path_done(path, np.array([6.0, 5.0]), 0.5)  # past, but far off the line
