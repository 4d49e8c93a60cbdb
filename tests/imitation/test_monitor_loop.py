"""`orchardnav monitor fit|assist` on a tiny loop: the monitor fitted, chosen, judged and flown."""

import json

import pytest

from orchardnav.models.monitor import SCORES


@pytest.mark.filterwarnings("ignore:no validation set")
def test_orchardnav_monitor_fits_chooses_and_judges_on_a_loop(watched_loop, tmp_path):
    from typer.testing import CliRunner

    from orchardnav.cli.main import app
    from orchardnav.models.monitor import load_monitor

    res = CliRunner().invoke(app, ["monitor", "fit", "--workdir", str(watched_loop),
                                   "--out", str(tmp_path / "m"), "--horizon-s", "0.5", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "alarm:" in res.output and "held-out AUC" in res.output
    rep = json.loads((tmp_path / "m" / "monitor.json").read_text())
    assert list(rep["policies"]) == ["iter_0/policy"] and rep["policies"]["iter_0/policy"]["takeovers"] > 0
    assert set(rep["scores"]) == set(SCORES) and (tmp_path / "m" / "monitor.png").is_file()
    mon = load_monitor(tmp_path / "m" / "monitor")
    assert mon.cfg.score == rep["alarm"]["score"] and mon.cfg.threshold == rep["alarm"]["threshold"]


def test_orchardnav_monitor_refuses_a_folder_that_is_no_loop(tmp_path):
    from orchardnav.cli.main import run

    assert run(["monitor", "fit", "--workdir", str(tmp_path), "--out", str(tmp_path / "m")]) == 2
    assert not (tmp_path / "m").exists()


@pytest.mark.filterwarnings("ignore:no validation set")
def test_orchardnav_monitor_assist_flies_the_same_flights_with_and_without_it(watched_loop, tmp_path):
    from typer.testing import CliRunner

    from orchardnav.cli.main import app
    from orchardnav.imitation.monitor import monitor_loop

    monitor_loop(watched_loop, tmp_path / "m", horizon_s=0.5)
    monitor = load_alarmed(tmp_path / "m" / "monitor", threshold=-1.0)  # alarms on every tick
    res = CliRunner().invoke(app, ["monitor", "assist", "--monitor", str(monitor), "--controller",
                                   str(watched_loop / "iter_1" / "policy"), "--out", str(tmp_path / "a"),
                                   "--rows", "2", "--flights", "1", "--row-length", "6",
                                   "--image-size", "32", "--workers", "1", "--pilot", "late",
                                   "--no-progress"])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "a" / "assist.json").read_text())
    without, with_ = rep["arms"]["without"], rep["arms"]["with"]
    assert without["alarms"] == 0 and with_["alarms"] >= 1 and with_["flights"] == without["flights"] == 1
    if with_["takeovers"] and without["takeovers"]:  # an alerted pilot reacts sooner
        assert with_["reaction_s_mean"] < without["reaction_s_mean"]
    assert rep["pilot_ticks_difference"]["n"] == 1


def load_alarmed(run, threshold):
    """A copy of the monitor at ``run`` that alarms on ``score ≥ threshold`` ('command')."""
    from orchardnav.models.monitor import load_monitor, save_monitor

    mon = load_monitor(run).with_alarm("command", threshold)
    return save_monitor(mon, run.parent / "always")
