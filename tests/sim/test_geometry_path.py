"""The watching pilot's anticipation: the path a drone will fly at its speed and turn."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchardnav.sim.geometry import path_clearance, predicted_path


def test_a_straight_path_runs_along_the_velocity():
    path = predicted_path(np.array([1.0, 2.0, 1.8]), np.array([0.6, 0.0, 0.0]), 0.0, horizon_s=1.0,
                          step_s=0.5)
    np.testing.assert_allclose(path, [[1.0, 2.0], [1.3, 2.0], [1.6, 2.0]], atol=1e-12)


def test_a_turning_path_is_an_arc_of_radius_speed_over_yaw_rate():
    v, w = 0.6, math.radians(45)
    path = predicted_path(np.zeros(3), np.array([v, 0.0, 0.0]), w, horizon_s=math.pi / w, step_s=0.01)
    r = v / w
    centre = np.array([0.0, r])  # turning left (+): the centre is on the left
    np.testing.assert_allclose(np.hypot(*(path - centre).T), r, atol=1e-9)
    assert path[-1] == pytest.approx([0.0, 2 * r], abs=0.01)  # half a circle: facing back


def test_path_clearance_sees_the_tree_the_turn_leads_into_before_the_nose_does():
    tree = np.array([[1.18, 0.78, 0.1, 1.0]])  # ahead and to the left, not on the heading
    straight = predicted_path(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0)
    left = predicted_path(np.zeros(3), np.array([1.0, 0.0, 0.0]), math.radians(45))
    assert path_clearance(tree, straight) > 0.3
    assert path_clearance(tree, left) < 0.0
    assert path_clearance(np.zeros((0, 4)), left) == math.inf
