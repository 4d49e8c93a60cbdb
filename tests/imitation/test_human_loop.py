"""The imitation loop with a person as the pilot: scripted input in a headless window."""

from __future__ import annotations

import json

import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.imitation.human import PILOT_FILE, ROWS_FILE, PersonFlier, SittingEnded, check_pilot
from orchardnav.imitation.loop import run_dagger
from orchardnav.imitation.profile import tiny_profile
from orchardnav.keys import AGENT, PILOT
from orchardnav.pilot.human import PilotInput


class Script:
    """A person as a list of frames: take over every ``every`` frames, steer ``yaw``; quit at ``quit_at``."""

    takeover_label = "SPACE"
    steering = "scripted"

    def __init__(self, every: int = 40, yaw: float = 0.3, quit_at: int | None = None) -> None:
        self.frame, self.every, self.yaw, self.quit_at = 0, every, yaw, quit_at

    def poll(self) -> PilotInput:
        self.frame += 1
        if self.quit_at is not None and self.frame >= self.quit_at:
            return PilotInput(quit=True)
        return PilotInput(yaw=self.yaw, takeover=self.frame % self.every == 0, restart=self.frame == 3)

    def close(self) -> None:
        pass


@pytest.fixture()
def window(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from orchardnav.teleop.window import Window

    w = Window("test")
    yield w
    w.close()


def test_a_person_flies_the_loop_and_a_cut_sitting_goes_on(tmp_path, window):
    from orchardnav.data.reader import FlightDataset

    workdir = tmp_path / "w"
    profile = tiny_profile()
    check_pilot(workdir, "human:keyboard")
    # the first sitting ends (Esc) during the demonstration
    with pytest.raises(SittingEnded):
        run_dagger(workdir, profile, workers=1, progress=False,
                   flier=PersonFlier(window, Script(quit_at=50), realtime=False, log=lambda s: None))
    assert not (workdir / ROWS_FILE).exists()
    # the next sitting flies it again, then the policy's row with take-overs
    flier = PersonFlier(window, Script(), realtime=False, log=lambda s: None, rows_file=workdir / ROWS_FILE)
    summary = run_dagger(workdir, profile, workers=1, progress=False, flier=flier)
    assert [r["iteration"] for r in summary["iterations"]] == [0, 1]
    rows = [json.loads(line) for line in (workdir / ROWS_FILE).read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1]
    assert rows[1]["takeovers"] >= 1 and rows[0]["takeovers"] == 0  # a demonstration has none
    ds = FlightDataset(workdir / "dataset")
    (agents,) = [e for e in ds.episodes if e.meta.iteration == 1]
    ticks = ds.episode_ticks(agents.id)
    assert set(ticks["controlled_by"]) == {AGENT, PILOT}
    assert "pilot:human" in agents.meta.tags and "reaction_s" in ticks.columns
    assert summary["iterations"][1]["intervention_rate"] > 0


def test_a_person_and_the_simulated_pilot_never_share_a_workdir(tmp_path):
    check_pilot(tmp_path / "w", "human:keyboard")
    assert json.loads((tmp_path / "w" / PILOT_FILE).read_text()) == {"pilot": "human:keyboard"}
    with pytest.raises(OrchardNavError, match="flown by the pilot 'human:keyboard'"):
        check_pilot(tmp_path / "w", "simulated")
    (tmp_path / "s" / "iter_0" / "flights").mkdir(parents=True)
    (tmp_path / "s" / "iter_0" / "flights" / "x.json").write_text("{}")
    with pytest.raises(OrchardNavError, match="flown by the simulated pilot"):
        check_pilot(tmp_path / "s", "human:gamepad")
    check_pilot(tmp_path / "s", "simulated")  # no marker, nothing to refuse


def test_the_command_line_refuses_what_a_person_cannot_fly(tmp_path):
    from typer.testing import CliRunner

    from orchardnav.cli.main import app

    runner = CliRunner()
    res = runner.invoke(app, ["dagger", "--workdir", str(tmp_path / "w"), "--profile", "tiny",
                              "--pilot", "human:wheel", "--no-progress"])
    assert res.exit_code != 0 and "human:gamepad" in str(res.exception)
    res = runner.invoke(app, ["eval", "seeds", "--workdir", str(tmp_path / "s"), "--profile", "tiny",
                              "--pilot", "human", "--no-progress"])
    assert res.exit_code != 0 and "orchardnav dagger" in str(res.exception)
