"""Closed loop: a VAE controller trained on a few minutes of the pilot's flying flies a training
row alone farther before a collision than a constant command and than a policy fitted on
shuffled commands (the VAE controller's acceptance check). Slow: it renders and trains for minutes.

Run with ``pytest -m slow tests/train/test_closed_loop.py``.
"""

import dataclasses

import pytest
from train_helpers import fly_training_rows_alone

from orchardnav.controller import ConstantController
from orchardnav.imitation import aggregate, fit, quick_profile, roll_out
from orchardnav.imitation.profile import demonstrations_only
from orchardnav.imitation.steps import vae_run_for
from orchardnav.models.registry import load_controller

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore:no validation set")]

FLIGHTS = 6
"""Unwatched flights per controller (rows 0–5 of the training orchard, one each, in the
season, time of day and weather each was demonstrated in)."""


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from orchardnav.train.policy import train_policy

    workdir = tmp_path_factory.mktemp("closed_loop")
    # A few minutes of the pilot's flying: the quick profile's demonstrations (6 rows × 20 m ≈ 3.5 min).
    profile = demonstrations_only(quick_profile())
    results = roll_out(profile, 0, workdir, workers=None, progress=False)
    aggregate(workdir, results)
    policy = fit(profile, 0, workdir)
    shuffled_cfg = dataclasses.replace(profile.policy, shuffle_commands=True)
    shuffled = train_policy(vae_run_for(workdir, 0), workdir / "dataset", workdir / "shuffled", shuffled_cfg)
    return profile, policy, shuffled


def test_policy_flies_farther_alone_than_constant_and_shuffled(trained):
    from orchardnav.sim.env import OrchardRowEnv

    profile, policy, shuffled = trained
    env = OrchardRowEnv(sim_config=profile.sim)
    seeds = [9000 + i for i in range(FLIGHTS)]
    d_policy = fly_training_rows_alone(env, load_controller(policy), profile, seeds)
    d_zero = fly_training_rows_alone(env, ConstantController(0.0), profile, seeds)
    d_shuffled = fly_training_rows_alone(env, load_controller(shuffled), profile, seeds)
    env.close()
    msg = f"policy {d_policy.round(1)}, zero {d_zero.round(1)}, shuffled {d_shuffled.round(1)}"
    print(msg)
    assert d_policy.mean() > d_zero.mean(), msg
    assert d_policy.mean() > d_shuffled.mean(), msg
