"""`orchardnav data …`: import, info, merge, export-frames; bad input exits 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from data_helpers import record, write_flight
from PIL import Image
from typer.testing import CliRunner

from orchardnav.cli.main import app
from orchardnav.data import FlightDataset

runner = CliRunner()


def _ok(*args: str) -> str:
    result = runner.invoke(app, ["data", *args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def test_info_json_and_text(dataset: Path) -> None:
    info = json.loads(_ok("info", str(dataset), "--json"))
    assert info["episodes"] == 2 and info["ticks"] == 20 and info["pilot_ticks"] == 10
    assert info["iterations"] == {"0": 10, "1": 10}
    assert sum(info["command_histogram"]["counts"]) == 20
    text = _ok("info", str(dataset))
    assert "episodes       2" in text and "#" in text and "[-1.0, -0.8)" in text


def test_import_neptune_merge_and_export(tmp_path: Path, dataset: Path) -> None:
    write_flight(tmp_path / "flights" / "a", n=3)
    _ok("import", "neptune", str(tmp_path / "flights"), str(tmp_path / "real"),
        "--tag", "field", "--no-progress")
    _ok("merge", str(dataset), str(tmp_path / "real"), str(tmp_path / "all"))
    ds = FlightDataset(tmp_path / "all")
    assert [e.meta.source for e in ds.episodes] == ["sim", "sim", "neptune"]
    assert len(ds) == 23 and ds.image(2, 0).shape == (48, 64, 3)
    assert len(FlightDataset(dataset).episodes) == 2  # sources untouched
    sheet = tmp_path / "sheet.png"
    _ok("export-frames", str(tmp_path / "all"), str(sheet), "--max-frames", "6",
        "--width", "64", "--columns", "3")
    assert Image.open(sheet).size == (3 * 64, 2 * 48)
    video = tmp_path / "v.mp4"
    _ok("export-frames", str(dataset), str(video), "--episode", "1", "--width", "64")
    assert video.stat().st_size > 0


def test_import_rosbag_cli(tmp_path: Path) -> None:
    from test_import_rosbag import write_bag

    bags = [write_bag(tmp_path / "a.bag", ros2=False), write_bag(tmp_path / "b.bag", False)]
    _ok("import", "rosbag", *map(str, bags), str(tmp_path / "ds"), "--no-progress")
    assert len(FlightDataset(tmp_path / "ds").episodes) == 2


@pytest.mark.parametrize("args", [["info", "{tmp}/nowhere"],
                                  ["import", "neptune", "{tmp}/bad", "{tmp}/out"]])
def test_errors_exit_2_with_one_line(tmp_path: Path, args: list[str]) -> None:
    write_flight(tmp_path / "bad", n=3)
    (tmp_path / "bad" / "color" / "0000001.png").unlink()
    argv = [a.format(tmp=tmp_path) for a in args]
    proc = subprocess.run([sys.executable, "-m", "orchardnav.cli.main", "data", *argv],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("orchardnav: error")]
    assert len(lines) == 1 and str(tmp_path) in lines[0]
    assert not (tmp_path / "out").exists()


def test_merge_append_is_idempotent_per_source(tmp_path: Path, dataset: Path) -> None:
    dst = tmp_path / "all"
    _ok("merge", str(dataset), str(dst))
    assert "merged 0 episode(s)" in _ok("merge", str(dataset), str(dst), "--append")
    assert len(FlightDataset(dst).episodes) == 2
    # the same source twice in one call, and through a dataset merged from it: still once
    _ok("merge", str(dataset), str(tmp_path / "copy"))
    _ok("merge", str(dataset), str(dataset), str(tmp_path / "copy"), str(dst), "--append")
    assert len(FlightDataset(dst).episodes) == 2
    # another source is added
    other = tmp_path / "other"
    record(other, episodes=1)
    assert "merged 1 episode(s)" in _ok("merge", str(other), str(dst), "--append")
    assert len(FlightDataset(dst).episodes) == 3


def test_import_append_is_idempotent_per_source(tmp_path: Path) -> None:
    from test_import_rosbag import write_bag

    write_flight(tmp_path / "flights" / "a", n=3)
    dst = tmp_path / "real"
    _ok("import", "neptune", str(tmp_path / "flights"), str(dst), "--no-progress")
    out = _ok("import", "neptune", str(tmp_path / "flights"), str(dst), "--append", "--no-progress")
    assert "imported 0 flight(s)" in out
    _ok("import", "neptune", str(tmp_path / "flights" / "a"), str(dst), "--append", "--no-progress")
    write_flight(tmp_path / "flights" / "b", n=3)
    assert "imported 1 flight(s)" in _ok("import", "neptune", str(tmp_path / "flights"), str(dst),
                                         "--append", "--no-progress")
    assert len(FlightDataset(dst).episodes) == 2
    bag = write_bag(tmp_path / "a.bag", ros2=False)
    for _ in range(2):
        _ok("import", "rosbag", str(bag), str(dst), "--append", "--no-progress")
    assert [e.meta.source for e in FlightDataset(dst).episodes] == ["neptune", "neptune", "rosbag"]


def test_export_frames_refuses_an_existing_file_unless_forced(tmp_path: Path, dataset: Path) -> None:
    sheet = tmp_path / "sheet.png"
    sheet.write_bytes(b"old")
    result = runner.invoke(app, ["data", "export-frames", str(dataset), str(sheet)])
    assert result.exit_code != 0 and sheet.read_bytes() == b"old"
    _ok("export-frames", str(dataset), str(sheet), "--width", "32", "--force")
    assert Image.open(sheet).size[0] == 8 * 32
