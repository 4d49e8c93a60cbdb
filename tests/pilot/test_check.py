"""The expert's step-response check, as an instrument: it passes the pilot and fails bad ones."""

import dataclasses
import json
import shlex
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from orchardnav.cli.main import app, run
from orchardnav.pilot.check import fly_step, open_lane, overshoot, run_check, settling_time
from orchardnav.pilot.check_config import StepCheckConfig
from orchardnav.pilot.expert import Expert, ExpertConfig
from orchardnav.sim.config import SimConfig
from orchardnav.sim.control import ControlConfig
from orchardnav.sim.disturbances import DisturbanceConfig
from orchardnav.sim.flight import OrchardSim

SMALL = StepCheckConfig(speeds=(0.6, 1.0), n_seeds=1, window_s=6.0, hover_s=10.0)
"""One seed, the slowest and fastest speeds, shorter windows: ≈ 3 s."""


def test_overshoot_and_settling_time():
    t = np.arange(6) * 0.5
    e = np.array([1.0, 0.2, -0.3, -0.04, 0.02, 0.0])
    assert overshoot(e, 1.0) == pytest.approx(0.3)
    assert overshoot(-e, -1.0) == pytest.approx(0.3)
    assert overshoot(np.abs(e), 1.0) == 0.0
    assert settling_time(t, e, 0.05) == pytest.approx(1.5)  # inside ±0.05 from t = 1.5 s on
    assert settling_time(t, e, 2.0) == 0.0
    assert settling_time(t, np.append(e[:-1], 0.1), 0.05) is None  # outside at the end: never


def test_the_expert_meets_the_required_step_responses():
    result = run_check(SMALL, seed=0)
    assert result["passed"], result["failures"]
    req = result["required"]
    for speed in ("0.6", "1"):
        assert result["heading"][speed]["overshoot_deg"] <= req["max_heading_overshoot_deg"]
        assert result["lateral"][speed]["overshoot_m"] <= req["max_lateral_overshoot"]
        for case in ("heading", "lateral"):
            assert result[case][speed]["settling_s"] <= req["max_settling_s"]
    assert result["hover_drift_mps"] <= req["max_hover_drift"]


def test_the_check_fails_a_poorly_damped_pilot_and_a_drifting_hover():
    weaving = ExpertConfig(heading_gain=1.2, lookahead_time=0.5)  # zeta = 0.39
    drifting = SimConfig(control=ControlConfig(kp_vy=1.0, ki_vy=0.0))  # the P-only lateral loop
    result = run_check(SMALL, weaving, drifting, seed=0)
    assert not result["passed"]
    text = " ".join(result["failures"])
    assert "heading step at 0.6 m/s: overshoot" in text and "hover drift" in text


def test_sim_expert_check_as_the_docs_print_it(tmp_path, monkeypatch):
    # docs/dagger.md, the expert's steering: the first command as printed (its --out in a
    # temporary folder), the second parsed (ten seeds take too long for a test).
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, shlex.split("sim expert --check --out outputs/expert-check"))
    assert res.exit_code == 0, res.output
    shown = json.loads(res.output)
    assert shown["passed"] and shown["seeds"] == [0, 1, 2] and "traces" not in shown
    saved = json.loads((tmp_path / "outputs/expert-check/check.json").read_text())
    assert set(saved["traces"]) == {"heading", "lateral"}
    assert (tmp_path / "outputs/expert-check/step_responses.png").stat().st_size > 10_000
    docs = (Path(__file__).parents[2] / "docs" / "dagger.md").read_text()
    assert "`orchardnav sim expert --check --out outputs/expert-check`" in docs
    second = "sim expert --check --seed 200 --check-seeds 10 --out outputs/expert-check-200"
    assert f"`orchardnav {second}`" in docs.replace("\n", " ")
    expert = typer.main.get_command(app).commands["sim"].commands["expert"]  # type: ignore[attr-defined]
    ctx = expert.make_context("expert", shlex.split(second)[2:])  # parses, runs nothing
    assert ctx.params["check"] and ctx.params["seed"] == 200 and ctx.params["check_seeds"] == 10


@pytest.mark.parametrize("args, message", [
    (["--check", "--row", "2"], "--row"),
    (["--check", "--presets", "walnut"], "--presets"),
    (["--check", "--check-seeds", "0"], "--check-seeds"),
    (["--check-seeds", "2"], "add --check"),
    (["--no-check-gusts"], "add --check"),
])
def test_sim_expert_check_refuses_what_it_does_not_use(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    assert run(["sim", "expert", *args, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_in_gusts_the_response_is_the_stepped_flight_less_its_unstepped_twin():
    """The twin flies the same seed's gusts without the step: the response starts at the step
    and differs from the raw error by the twin's own error (its holding of the line in gusts);
    in still air there is no twin's error to take away."""
    cfg = dataclasses.replace(SMALL, window_s=3.0)
    for gusts in (True, False):
        dist = SimConfig().disturbances if gusts else DisturbanceConfig.off()
        sim = OrchardSim(open_lane(row_length=40.0), SimConfig(disturbances=dist, max_time_s=None))
        try:
            flown = dataclasses.replace(cfg, gusts=gusts)
            t, response, raw = fly_step(sim, Expert(), 0.6, "lateral", flown, 3)
        finally:
            sim.close()
        assert response[0] == pytest.approx(0.5, abs=0.02) and t[0] == 0.0
        if gusts:
            assert 1e-4 < np.abs(raw - response).max() < 0.1
        else:
            np.testing.assert_array_equal(raw, response)
