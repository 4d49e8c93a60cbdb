"""`world.lanes`: the lane gap measured exactly as the simulator's geometry measures it."""

import math

import numpy as np
import pytest

from orchardnav.pilot.intervention import InterventionConfig
from orchardnav.sim import constants as C
from orchardnav.sim.geometry import ObstacleField, corridor_bounds
from orchardnav.world import lanes as L
from orchardnav.world import make_orchard
from orchardnav.world.conditions import HEIGHT_RANGE


def _sorted(circles):
    return circles[np.lexsort(circles.T[::-1])]


def test_copied_constants_match_their_sources():
    assert (L.HULL_RADIUS, L.HULL_HALF_HEIGHT) == (C.COLLISION_RADIUS, C.COLLISION_HALF_HEIGHT)
    side = InterventionConfig().side_takeover
    assert side == L.SIDE_TAKEOVER
    clearance = L.LANE_CLEARANCE
    assert clearance == pytest.approx(2 * C.COLLISION_RADIUS + 2 * side) and clearance == pytest.approx(1.6)
    assert HEIGHT_RANGE is L.HEIGHT_RANGE
    assert L.FLIGHT_HEIGHTS[0] == pytest.approx(1.6) and L.FLIGHT_HEIGHTS[-1] == pytest.approx(2.0)
    assert len(L.FLIGHT_HEIGHTS) == 9
    field = ObstacleField(make_orchard(preset="mixed", seed=0, row_length=10.0))
    assert field.height_bin == L.HEIGHT_BIN


@pytest.mark.parametrize(("preset", "season", "seed"), [("almond", "spring", 3), ("walnut", "winter", 5),
                                                       ("mixed", "autumn", 7)])
def test_circles_are_the_simulators_and_the_gap_its_corridor(preset, season, seed):
    spec = make_orchard(preset=preset, season=season, seed=seed, row_length=40.0)
    field = ObstacleField(spec)
    half = spec.row_spacing / 2
    xs = np.arange(-3.0, spec.row_length + 3.0, 0.01)
    for z in (1.6, 1.8, 2.0):
        ours = L.obstacle_circles(spec.trees, (round(z / L.HEIGHT_BIN) * L.HEIGHT_BIN,))
        theirs = field.circles_at(z)
        np.testing.assert_array_equal(_sorted(ours), _sorted(theirs))
        for lane in (0, spec.n_lanes // 2, spec.n_lanes - 1):
            y = spec.lane_center_y(lane)
            bounds = np.array([corridor_bounds(theirs, x, y, half) for x in xs])  # (X, 2) right, left
            sampled = float((bounds[:, 1] - bounds[:, 0]).min()) + 2 * C.COLLISION_RADIUS
            exact = L.narrowest_gap(ours, y, half)
            assert exact <= sampled + 1e-9 and sampled - exact < 2e-3  # exact is the true minimum
            centred = float(np.minimum(bounds[:, 1] - y, y - bounds[:, 0]).min())
            assert L.centre_margin(ours, y, half) == pytest.approx(centred, abs=2e-3)


def test_union_of_heights_holds_every_height():
    spec = make_orchard(preset="almond", seed=1, row_length=30.0)
    union, half = L.obstacle_circles(spec.trees), spec.row_spacing / 2
    for z in L.FLIGHT_HEIGHTS:
        one = L.obstacle_circles(spec.trees, (z,))
        for lane in range(spec.n_lanes):
            y = spec.lane_center_y(lane)
            assert L.narrowest_gap(union, y, half) <= L.narrowest_gap(one, y, half)


def test_pair_gap_is_where_the_grown_discs_touch():
    # A left circle at (0, 1.5, r 0.2) and a right one at (0.5, −1.0, r 0.3): grown by the hull,
    # the discs (radii 0.5, 0.6) touch after closing 2.5 − sqrt(1.1² − 0.5²) in y.
    left = np.array([[0.0, 1.5, 0.2, 3.0]])
    right = np.array([[0.5, -1.0, 0.3, -3.0]])
    expected = 2.5 - math.sqrt(1.1**2 - 0.5**2) + 2 * L.HULL_RADIUS
    assert L.pair_gaps(left, right)[0, 0] == pytest.approx(expected)
    circles = np.vstack([left, right])
    assert L.narrowest_gap(circles, 0.0, 3.0) == pytest.approx(expected)
    far = np.array([[5.0, -1.0, 0.3, -3.0]])  # never beside the left one
    assert L.pair_gaps(left, far)[0, 0] == math.inf
    # nothing in the lane: the row spacing; one circle: its distance to the far row line
    assert L.narrowest_gap(np.zeros((0, 4)), 0.0, 3.0) == pytest.approx(6.0)
    assert L.narrowest_gap(left, 0.0, 3.0) == pytest.approx(1.5 + 3.0 - 0.2)
