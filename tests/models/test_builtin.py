"""The built-in reference controllers (`orchardnav.models.builtin`), and that every command
that flies a controller run takes them."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from orchardnav.cli.main import app
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models.registry import load_controller


def _obs(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {OBS_IMAGE: rng.integers(0, 255, (8, 8, 3), np.uint8), OBS_STATE: np.zeros(STATE_DIM, np.float32)}


def _flight(ctrl, n: int, seed: int = 0) -> list[float]:
    ctrl.reset()
    return [ctrl.select_action(_obs(seed)) for _ in range(n)]


def test_straight_never_steers():
    assert set(_flight(load_controller("builtin:straight"), 50)) == {0.0}


def test_weave_is_a_sine_of_its_amplitude_and_period_from_the_flights_start():
    cmds = _flight(load_controller("builtin:weave:0.4:2"), 61)
    assert max(cmds) == pytest.approx(0.4, abs=1e-3) and min(cmds) == pytest.approx(-0.4, abs=1e-3)
    assert cmds[0] == 0.0 and cmds[15] == pytest.approx(0.4) and cmds[60] == pytest.approx(0.0, abs=1e-9)
    assert _flight(load_controller("builtin:weave:0.4:2"), 61) == cmds  # reset: the same again


def test_random_is_seeded_by_its_seed_and_the_flights_first_frame():
    walk = load_controller("builtin:random:3")
    a, b = _flight(walk, 300, seed=1), _flight(walk, 300, seed=1)
    assert a == b and all(-1.0 <= c <= 1.0 for c in a)
    assert _flight(walk, 300, seed=2) != a  # another flight, another walk
    assert _flight(load_controller("builtin:random:4"), 300, seed=1) != a
    assert 0.2 < float(np.std(a)) < 0.8 and math.isfinite(sum(a))


@pytest.mark.parametrize("name", ["builtin:nope", "builtin:weave:2", "builtin:weave:a", "builtin:random:1.5",
                                  "builtin:straight:1"])
def test_a_bad_builtin_is_one_clear_error(name):
    with pytest.raises(OrchardNavError, match="builtin"):
        load_controller(name)


def test_eval_fly_flies_a_builtin_with_the_pilot_watching(tmp_path):
    res = CliRunner().invoke(app, ["eval", "fly", "--controller", "builtin:straight", "--out",
                                   str(tmp_path / "o"), "--rows", "6", "--flights", "1", "--row-length", "8"])
    assert res.exit_code == 0, res.output
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["controller"] == "builtin:straight" and metrics["rollouts"]["flights"] == 1
