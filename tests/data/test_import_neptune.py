"""Import of the authors' folder layout: mapping, command sign, extras, and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from data_helpers import NEPTUNE_COLUMNS, frame, write_flight

from orchardnav.data import FlightDataset
from orchardnav.data.neptune import import_neptune
from orchardnav.errors import OrchardNavError


def test_import_maps_state_sign_mode_and_extras(tmp_path: Path) -> None:
    src = tmp_path / "flights"
    write_flight(src / "iter0" / "flight_a", n=6, cmd=0.5)
    write_flight(src / "iter1" / "flight_b", n=4, ai=[True, True, False, False], cmd=-0.25)
    dst = tmp_path / "ds"
    assert import_neptune(src, dst, tags=("field",), progress=False) == 2
    ds = FlightDataset(dst)
    a, b = ds.episodes
    assert a.meta.source == "neptune" and a.meta.iteration == 0 and b.meta.iteration == 1
    assert a.meta.tags == ("field",) and a.complete and a.n_ticks == 6
    assert a.codec == "png"  # the source files kept as they are
    df = ds.ticks(episodes=[a.id])
    col = {c: k for k, c in enumerate(NEPTUNE_COLUMNS)}
    r = df.iloc[2]
    # Their positive control_cmd turns right: ours is the opposite sign.
    assert r["command"] == pytest.approx(-0.5)
    assert r["roll"] == pytest.approx(col["roll_rad"] + 0.02)
    assert r["pitch"] == pytest.approx(col["pitch_rad"] + 0.02)
    assert r["body_vx"] == pytest.approx(col["body_linear_x"] + 0.02)
    assert r["body_vy"] == pytest.approx(col["body_linear_y"] + 0.02)
    assert r["yaw_rate"] == pytest.approx(col["body_angular_z"] + 0.02)
    assert r["height"] == pytest.approx(col["odom_rel_height"] + 0.02)
    assert r["timestamp"] == pytest.approx(100.0 + 2 / 15)
    # Extra columns kept under their own names.
    assert r["utm_pos_x"] == pytest.approx(col["utm_pos_x"] + 0.02)
    assert r["yaw_rad"] == pytest.approx(col["yaw_rad"] + 0.02)
    assert df["controlled_by"].tolist() == ["agent", "pilot"] * 3
    assert math.isnan(df["pilot_command"].iloc[0]) and df["pilot_command"].iloc[1] == -0.5
    np.testing.assert_array_equal(ds.image(a.id, 3), frame(3))
    dfb = ds.ticks(episodes=[b.id])
    assert dfb["controlled_by"].tolist() == ["agent", "agent", "pilot", "pilot"]
    assert dfb["command"].tolist() == [0.25] * 4
    # Appending another import adds episodes after the existing ones.
    write_flight(tmp_path / "more" / "c", n=3)
    import_neptune(tmp_path / "more", dst, append=True, iteration=2, progress=False)
    ds = FlightDataset(dst)
    assert [e.id for e in ds.episodes] == [0, 1, 2] and ds.episode(2).meta.iteration == 2


def _csv(folder: Path) -> Path:
    return folder / "states.csv"


def _truncate(f: Path) -> str:
    text = _csv(f).read_text()
    _csv(f).write_text(text[: text.rstrip().rfind(",")])
    return "line 5"


def _nan(f: Path) -> str:
    lines = _csv(f).read_text().splitlines()
    cells = lines[3].split(",")
    cells[8] = "nan"
    lines[3] = ",".join(cells)
    _csv(f).write_text("\n".join(lines) + "\n")
    return "line 4: column roll_rad"


def _missing_image(f: Path) -> str:
    (f / "color" / "0000002.png").unlink()
    return "0000002.png: missing"


def _unreadable_image(f: Path) -> str:
    (f / "color" / "0000001.png").write_bytes(b"not a png")
    return "0000001.png: not a readable image"


def _extra_row(f: Path) -> str:
    lines = _csv(f).read_text().splitlines()
    _csv(f).write_text("\n".join(lines + [lines[-1]]) + "\n")
    return "4 images in color/ but 5 rows"


def _missing_column(f: Path) -> str:
    lines = _csv(f).read_text().splitlines()
    lines = [",".join(line.split(",")[:-1]) for line in lines]
    _csv(f).write_text("\n".join(lines) + "\n")
    return "missing columns ['ai_mode']"


def _bad_mode(f: Path) -> str:
    text = _csv(f).read_text().replace("True", "maybe", 1)
    _csv(f).write_text(text)
    return "ai_mode is 'maybe'"


@pytest.mark.parametrize("spoil", [_truncate, _nan, _missing_image, _unreadable_image,
                                   _extra_row, _missing_column, _bad_mode])
def test_bad_input_names_file_and_row_and_leaves_dst(tmp_path: Path, spoil) -> None:
    src = tmp_path / "flights"
    write_flight(src / "ok", n=4)
    write_flight(src / "spoilt", n=4)
    expected = spoil(src / "spoilt")
    # A new destination is not created …
    with pytest.raises(OrchardNavError, match="spoilt") as err:
        import_neptune(src, tmp_path / "new", progress=False)
    assert expected in str(err.value)
    assert not (tmp_path / "new").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # … and an existing one is left as it was.
    write_flight(tmp_path / "first" / "f", n=2)
    import_neptune(tmp_path / "first", tmp_path / "old", progress=False)
    before = sorted(p.relative_to(tmp_path / "old") for p in (tmp_path / "old").rglob("*"))
    with pytest.raises(OrchardNavError):
        import_neptune(src, tmp_path / "old", append=True, progress=False)
    after = sorted(p.relative_to(tmp_path / "old") for p in (tmp_path / "old").rglob("*"))
    assert before == after and len(FlightDataset(tmp_path / "old").episodes) == 1


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    write_flight(tmp_path / "f", n=2)
    import_neptune(tmp_path / "f", tmp_path / "ds", progress=False)
    with pytest.raises(OrchardNavError, match="--append"):
        import_neptune(tmp_path / "f", tmp_path / "ds", progress=False)
    with pytest.raises(OrchardNavError, match="no flight folder"):
        import_neptune(tmp_path / "ds" / "ticks", tmp_path / "ds2", progress=False)
