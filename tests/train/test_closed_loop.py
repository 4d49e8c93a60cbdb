"""Closed loop: a VAE controller trained on a few minutes of the pilot's flying flies a training
row alone farther before a collision than a constant command and than a policy fitted on
shuffled commands (the VAE controller issue's check). Slow: it renders and trains for minutes.

Run with ``pytest -m slow tests/train/test_closed_loop.py``.
"""

import dataclasses

import numpy as np
import pytest

from orchardnav.models.controller import ConstantController
from orchardnav.models.registry import load_controller
from orchardnav.train.dagger import aggregate, fit, quick_profile, roll_out, vae_run_for

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore:no validation set")]

FLIGHTS = 6
"""Unwatched flights per controller (rows 0–5 of the training orchard, one each)."""


def _fly_alone(env, agent, profile, seeds):
    from orchardnav.eval.rollout import fly_alone

    out = []
    for i, seed in enumerate(seeds):
        opts = {"preset": profile.preset, "row": profile.rows[i % len(profile.rows)], "season": "summer",
                "row_length": profile.row_length, "orchard_seed": profile.orchard_seed}
        out.append(fly_alone(env, agent, seed, opts).distance)
    return np.array(out)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from orchardnav.train.policy import train_policy

    workdir = tmp_path_factory.mktemp("closed_loop")
    # A few minutes of the pilot's flying: the quick profile's demonstrations (6 rows × 20 m ≈ 3.5 min).
    profile = dataclasses.replace(quick_profile(), iterations=0)
    results = roll_out(profile, 0, workdir, workers=None, progress=False)
    aggregate(workdir, results)
    policy = fit(profile, 0, workdir)
    shuffled_cfg = dataclasses.replace(profile.policy, shuffle_commands=True)
    shuffled = train_policy(vae_run_for(workdir, 0), workdir / "dataset", workdir / "shuffled", shuffled_cfg)
    return profile, policy, shuffled


@pytest.mark.xfail(
    reason="known failure on the quick profile: its VAE's latent does not carry the steering signal "
    "(cross-validated R² of the pilot's command from the latent mean < 0; docs/dagger.md)",
    strict=False,
)
def test_policy_flies_farther_alone_than_constant_and_shuffled(trained):
    from orchardnav.sim.env import OrchardRowEnv

    profile, policy, shuffled = trained
    env = OrchardRowEnv(sim_config=profile.sim)
    seeds = [9000 + i for i in range(FLIGHTS)]
    d_policy = _fly_alone(env, load_controller(policy), profile, seeds)
    d_zero = _fly_alone(env, ConstantController(0.0), profile, seeds)
    d_shuffled = _fly_alone(env, load_controller(shuffled), profile, seeds)
    env.close()
    msg = f"policy {d_policy.round(1)}, zero {d_zero.round(1)}, shuffled {d_shuffled.round(1)}"
    assert d_policy.mean() > d_zero.mean(), msg
    assert d_policy.mean() > d_shuffled.mean(), msg
