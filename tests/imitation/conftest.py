"""Fixtures shared by the imitation tests."""

import pytest


@pytest.fixture(scope="session")
def watched_loop(tmp_path_factory):
    """A tiny VAE loop on two rows whose pilot takes over at a 4° heading error: take-overs to
    foretell (the damped expert's demonstrations leave the first policy few larger errors)."""
    import dataclasses
    import math

    from orchardnav.imitation.loop import run_dagger
    from orchardnav.imitation.profile import tiny_profile
    from orchardnav.pilot.intervention import InterventionConfig
    from orchardnav.pilot.shared_control import PilotConfig

    wary = InterventionConfig(heading_takeover=math.radians(4), heading_safe=math.radians(2),
                              handback_delay=(0.3, 0.0))
    profile = dataclasses.replace(tiny_profile(), rows=(1, 2), rollout_flights_per_row=2,
                                  pilot=PilotConfig(intervention=wary))
    workdir = tmp_path_factory.mktemp("watched") / "w"
    run_dagger(workdir, profile, workers=1, progress=False)
    return workdir
