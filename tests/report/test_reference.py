"""The fly-straight reference flies the reproduction's own flights with a controller that never steers."""

from __future__ import annotations

from orchardnav.report.profile import tiny_reproduce
from orchardnav.report.reference import fly_straight_reference


def test_the_reference_flies_the_last_iterations_and_every_place() -> None:
    profile = tiny_reproduce()
    ref = fly_straight_reference(profile, seed=0)
    rate = ref["intervention_rate"]
    assert rate["n"] == profile.loop.rollout_flights_per_row * len(profile.loop.rows)
    assert all(0.0 <= v <= 1.0 for v in rate["values"])
    dist = ref["distance_before_failure"]
    assert set(dist) == {"training_rows", "unseen_rows", *profile.orchards}
    assert dist["training_rows"]["n"] == profile.distance_flights
    longest = max(profile.loop.conditions.row_length, profile.orchard_row_length or 0.0) + 2.0  # m
    assert all(0.0 <= v <= longest for s in dist.values() for v in s["values"])
