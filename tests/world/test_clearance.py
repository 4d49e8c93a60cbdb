"""The generator's lane rule (`world.clearance`), asserted over many orchards.

Every lane of every preset and season, at the flight heights 1.6, 1.8 and 2.0 m, measured as the
simulator measures it (`world.lanes`, held equal to `sim.geometry` in test_lanes.py):

- the narrowest free gap, hull included, is at least `LANE_CLEARANCE` (1.6 m);
- without the protruding branches, a drone on the centre line has at least the pilot's side
  take-over margin (0.5 m) to each side;
- protruding branches are kept, and some still reach into that centred corridor.
"""

import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.world import PRESETS, SEASONS, make_orchard
from orchardnav.world.lanes import (
    HULL_RADIUS,
    LANE_CLEARANCE,
    SIDE_TAKEOVER,
    centre_margin,
    lane_gaps,
    narrowest_gap,
    obstacle_circles,
)

HEIGHTS = (1.6, 1.8, 2.0)
CASES = [(p, s) for p in sorted(PRESETS) for s in SEASONS]


def _check(preset: str, season: str, seeds: range) -> int:
    """Assert the rule on every lane of every orchard; the number of lanes a protrusion narrows."""
    narrowed = 0
    for seed in seeds:
        spec = make_orchard(preset=preset, season=season, seed=seed)
        half = spec.row_spacing / 2
        for z in HEIGHTS:
            solid = obstacle_circles(spec.trees, (z,))
            core = obstacle_circles(spec.trees, (z,), protruding=False)
            for lane in range(spec.n_lanes):
                y = spec.lane_center_y(lane)
                gap = narrowest_gap(solid, y, half)
                where = f"{preset} {season} seed {seed} row {lane} at {z} m"
                assert gap >= LANE_CLEARANCE, f"{where}: gap {gap:.4f} m"
                margin = centre_margin(core, y, half)
                assert margin >= SIDE_TAKEOVER, f"{where}: {margin:.4f} m beside a centred drone"
                narrowed += centre_margin(solid, y, half) < SIDE_TAKEOVER
    return narrowed


@pytest.mark.parametrize(("preset", "season"), CASES)
def test_every_lane_keeps_the_gap(preset, season):
    narrowed = _check(preset, season, range(20))
    if PRESETS[preset].protrude_rate > 0.12 and season != "winter":
        assert narrowed > 0, "protruding branches should still force turns"


@pytest.mark.slow
@pytest.mark.parametrize(("preset", "season"), CASES)
def test_every_lane_keeps_the_gap_over_200_seeds(preset, season):
    _check(preset, season, range(20, 220))


def test_lane_gaps_reports_the_narrowest_height():
    spec = make_orchard(preset="almond", seed=4)
    gaps = lane_gaps(spec)
    assert len(gaps) == spec.n_lanes and min(gaps) >= LANE_CLEARANCE
    assert min(gaps) < LANE_CLEARANCE + 0.05  # almond protrusions are cut back to the gap, not past it


def test_a_wider_min_gap_is_kept_and_a_too_wide_one_refused():
    spec = make_orchard(preset="walnut", seed=2, season="spring", min_gap=2.2)
    assert min(lane_gaps(spec)) >= 2.2
    core = obstacle_circles(spec.trees, protruding=False)
    y = spec.lane_center_y(3)
    assert centre_margin(core, y, spec.row_spacing / 2) >= 2.2 / 2 - HULL_RADIUS
    with pytest.raises(OrchardNavError, match="3.5"):
        make_orchard(preset="almond", min_gap=3.5)
    with pytest.raises(OrchardNavError, match="-0.1"):
        make_orchard(preset="mixed", min_gap=-0.1)


def test_the_rule_changes_nothing_where_lanes_are_open():
    wide = make_orchard(preset="mixed", seed=0, min_gap=0.0)
    assert make_orchard(preset="mixed", seed=0) == wide  # the mixed orchard's lanes are wide already
