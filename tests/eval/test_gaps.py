"""Controllers compared in rows with missing trees (`eval.gaps`)."""

from __future__ import annotations

import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.eval.failures import flight_orchard, missing_tree_slots
from orchardnav.eval.gaps import gap_arm, gap_check, gap_exposure, gap_specs, paired_arms
from orchardnav.eval.rollout import FlightResult, FlightSpec, RolloutConfig
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

GAPPY = FlightConditions(row=2, row_length=20.0, missing_rate=0.3)


def _result(key: str, x: np.ndarray, outcome: str, takeovers: list[dict],
            mode: str = "shared") -> FlightResult:
    xy = np.c_[x, np.full(len(x), 15.25)]
    metrics = {"outcome": outcome, "distance_m": float(x[-1] - x[0]), "agent_distance_m": float(x[-1] - x[0]),
               "failures": len(takeovers), "takeovers": takeovers}
    return FlightResult(FlightSpec(key=key, mode=mode, controller="c", conditions=GAPPY), metrics, xy,
                        np.zeros(len(x), bool), np.zeros(len(x)), takeovers=takeovers)


def _gap_and_clear_x() -> tuple[float, float]:
    slots = missing_tree_slots(flight_orchard(GAPPY), GAPPY.row)
    assert len(slots), "the test's orchard must miss a tree by lane 2"
    grid = np.linspace(0.0, 20.0, 401)
    near = np.min(np.abs(grid[:, None] - slots[None, :]), axis=1)
    assert near.max() > 3.0, "and have a stretch away from every gap"
    return float(slots[0]), float(grid[np.argmax(near)])


def test_the_ticks_at_a_gap_and_the_failures_there_are_counted():
    gap, clear = _gap_and_clear_x()
    at_gap = _result("a", np.full(10, gap), "collision", [{"tick": 9, "x_m": 5.0, "rules": ["collision"]}],
                     mode="alone")
    away = _result("b", np.r_[np.full(5, gap), np.full(15, clear)], "complete", [], mode="alone")
    assert gap_exposure(at_gap) == 1.0 and gap_exposure(away) == pytest.approx(0.25)
    watched = [_result("c", np.r_[np.full(5, gap), np.full(5, clear)], "complete",
                       [{"tick": 2, "x_m": 1.0, "rules": ["side"]},
                        {"tick": 7, "x_m": 3.0, "rules": ["side"]}])]
    arm = gap_arm([at_gap, away], watched)
    assert arm["alone"]["collisions"] == 1 and arm["alone"]["collisions_at_gap"] == 1
    assert arm["alone"]["completed"] == 1 and arm["alone"]["distance_m"]["n"] == 2
    w = arm["watched"]
    assert w["failures"] == 2 and w["failures_at_gap"] == 1 and w["gap_failure_share"] == 0.5
    assert w["gap_tick_share"] == pytest.approx(0.5)
    assert w["failures_by_flight"] == [2] and w["gap_failures_by_flight"] == [1]


def test_two_arms_are_paired_flight_by_flight():
    def arm(distances, failures, at_gap):
        return {"alone": {"distance_m": {"values": distances}},
                "watched": {"failures_by_flight": failures, "gap_failures_by_flight": at_gap}}

    ref = arm([20.0, 10.0, 15.0], [3, 1, 2], [2, 0, 1])
    d = paired_arms(arm([21.0, 12.0, 15.0], [1, 1, 0], [0, 0, 1]), ref)
    assert d["alone_distance_m"]["values"] == [1.0, 2.0, 0.0]
    assert d["watched_failures"]["values"] == [-2.0, 0.0, -2.0]
    assert d["watched_gap_failures"]["mean"] == pytest.approx(-2 / 3)
    assert d["watched_failures"]["ttest"]["dof"] == 2.0 and d["watched_failures"]["ttest"]["p"] is not None
    with pytest.raises(ValueError):  # not the same flights
        paired_arms(arm([1.0], [0], [0]), ref)


def test_every_controller_meets_the_same_flights():
    a = gap_specs("runs/a", "a", "alone", GAPPY, (2, 3), 2, seed=1)
    b = gap_specs("runs/b", "b", "alone", GAPPY, (2, 3), 2, seed=1)
    assert [(s.key, s.seed, s.conditions) for s in a] == [(s.key, s.seed, s.conditions) for s in b]
    assert len({s.seed for s in a}) == 4 and {s.conditions.row for s in a} == {2, 3}


def test_a_memoryless_and_a_memory_policy_fly_the_same_gap_rows(tmp_path):
    from orchardnav.config import to_dict
    from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
    from orchardnav.models.policy import PolicyConfig
    from orchardnav.models.vae import VAEConfig
    from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

    runs = {}
    for name, history in (("mlp", 1), ("memory", 3)):
        cfg = VAEControllerConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
                                  PolicyConfig(latent_dim=8, hidden=(16, 16), history=history,
                                               history_stride=2))
        folder = tmp_path / name
        folder.mkdir()
        save_weights(VAEController(cfg), folder / "model.safetensors", "vae_controller")
        write_run_config(folder, RunConfig("vae_controller", to_dict(cfg)))
        runs[name] = folder
    rollout = RolloutConfig(sim=SimConfig(image_width=32, image_height=32, max_time_s=10.0), record=False)
    conditions = FlightConditions(row_length=6.0, missing_rate=0.3)
    report = gap_check(runs, tmp_path / "out", conditions, rows=(2,), flights_per_row=1, rollout=rollout,
                       workers=1)
    assert report["reference"] == "mlp" and set(report["paired"]) == {"memory"}
    for arm in report["arms"].values():
        assert arm["alone"]["flights"] == arm["watched"]["flights"] == 1
        assert 0.0 <= arm["watched"]["gap_tick_share"] <= 1.0
    assert (tmp_path / "out" / "gaps.json").is_file()
    assert (tmp_path / "out" / "memory" / "watched" / "flights" / "r2-0.json").is_file()
    with pytest.raises(OrchardNavError, match="flights"):
        gap_check(runs, tmp_path / "bad", conditions, rows=(2,), flights_per_row=0)
