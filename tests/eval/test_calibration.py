"""`orchardnav eval calibrate`: the pilot alone and the reference controllers watched, per place."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from orchardnav.cli.main import app


def test_calibrate_tables_the_pilot_alone_and_each_reference_watched(tmp_path):
    out = tmp_path / "cal"
    args = ["eval", "calibrate", "--out", str(out), "--presets", "mixed", "--seasons", "summer",
            "--rows", "1", "--row-length", "8", "--image-size", "32", "--workers", "1", "--no-progress"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    report = json.loads((out / "calibration.json").read_text())
    who = [t["who"] for t in report["table"]]
    assert who == ["pilot", "builtin:straight", "builtin:weave", "builtin:random"]
    pilot, *refs = report["table"]
    assert pilot["flights"] == 1 and pilot["intervention_rate"] is None
    assert all(0.0 <= t["intervention_rate"] <= 1.0 and isinstance(t["separates"], bool) for t in refs)
    assert "| mixed | summer | the pilot alone |" in (out / "calibration.md").read_text()
    assert "collisions with the pilot watching" in res.output
    again = CliRunner().invoke(app, args)  # resumable: the flights are read back
    assert again.exit_code == 0 and json.loads((out / "calibration.json").read_text()) == report


def test_calibrate_refuses_an_unknown_preset_and_a_bad_builtin_before_making_anything(tmp_path):
    for bad in (["--presets", "pear"], ["--controllers", "builtin:nope"]):
        res = CliRunner().invoke(app, ["eval", "calibrate", "--out", str(tmp_path / "o"), *bad])
        assert res.exit_code != 0 and not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.parametrize("speed, seasons", [(0.6, ("spring", "autumn")), (1.0, ("summer", "winter"))])
def test_with_the_pilot_watching_no_reference_controller_ever_hits_a_tree(tmp_path, speed, seasons):
    """The instrument's promise, on a seed and rows the calibration table does not use, at the
    slowest and the fastest speed: the pilot alone completes every row, and no bad controller
    collides while it watches."""
    from orchardnav.eval.calibration import calibrate
    from orchardnav.eval.rollout import RolloutConfig
    from orchardnav.sim.config import SimConfig
    from orchardnav.world.conditions import FlightConditions

    report = calibrate(tmp_path / "cal", seasons=seasons, rows=(1, 6), flights=1,
                       conditions=FlightConditions(row_length=25.0, speed=speed), seed=11,
                       rollout=RolloutConfig(sim=SimConfig(image_width=32, image_height=32), record=False),
                       progress=False)
    assert report["pilot_alone_collisions"] == 0 and report["collisions_watched"] == 0, report["table"]
    assert all(t["completed"] == t["flights"] for t in report["table"]), report["table"]
