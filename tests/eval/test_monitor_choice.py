import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.eval.monitor import ScoredFlight, choose_and_judge
from orchardnav.models.monitor import SCORES


def _flight(episode, rng, n=300, dt=0.1):
    """A flight with take-overs at random ticks; 'recon' rises in the 1 s before each, the
    other scores are noise."""
    pilot = np.zeros(n, bool)
    recon = rng.normal(0.0, 0.1, n)
    for k in rng.choice(np.arange(30, n - 30, 40), size=3, replace=False):
        pilot[k:k + 10] = True
        recon[k - 10:k] += 1.0
    scores = {s: rng.normal(0.0, 1.0, n) for s in SCORES}
    scores["recon"] = recon
    return ScoredFlight(episode, scores, pilot, dt, agent_distance_m=float((~pilot).sum() * dt * 0.6))


def test_the_score_that_rises_before_take_overs_is_chosen_and_foretells_them():
    rng = np.random.default_rng(0)
    flights = [_flight(i, rng) for i in range(8)]
    rep = choose_and_judge(flights, horizon_s=1.0, budget_per_100m=2.0, seed=0)
    assert rep["alarm"]["score"] == "recon" and rep["horizon_ticks"] == 10
    held = rep["scores"]["recon"]["held_out"]
    assert held["auc"] > 0.95 and held["foretold_fraction"] > 0.8
    assert 0 < held["lead_time_s_median"] <= 1.0
    noise = rep["scores"]["latent"]["held_out"]
    assert abs(noise["auc"] - 0.5) < 0.1
    assert sorted(rep["choice_episodes"] + rep["held_out_episodes"]) == list(range(8))
    assert not set(rep["choice_episodes"]) & set(rep["held_out_episodes"])
    again = choose_and_judge(flights, 1.0, 2.0, seed=0)
    assert again["held_out_episodes"] == rep["held_out_episodes"]  # seeded


def test_flights_without_a_take_over_or_too_few_flights_are_refused():
    rng = np.random.default_rng(1)
    quiet = [ScoredFlight(i, {s: rng.normal(0, 1, 50) for s in SCORES}, np.zeros(50, bool), 0.1, 3.0)
             for i in range(4)]
    with pytest.raises(OrchardNavError, match="near a take-over and far"):
        choose_and_judge(quiet, 1.0, 2.0, 0)
    with pytest.raises(OrchardNavError, match="at least 2"):
        choose_and_judge(quiet[:1], 1.0, 2.0, 0)
