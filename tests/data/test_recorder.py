"""Recorder and reader: round trip, append across openings, filters, bad calls."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from data_helpers import frame, record

from orchardnav.data import EpisodeMeta, FlightDataset, Recorder
from orchardnav.data import codec as codecs
from orchardnav.errors import OrchardNavError
from orchardnav.keys import STATE_NAMES
from orchardnav.tick import EncodedFrame, Tick
from orchardnav.world.conditions import FlightConditions


@pytest.mark.parametrize("codec", ["raw", "png", "jpeg"])
def test_round_trip(tmp_path: Path, codec: str) -> None:
    root = tmp_path / "ds"
    record(root, episodes=2, ticks=10, codec=codec)
    ds = FlightDataset(root)
    assert [e.id for e in ds.episodes] == [0, 1]
    e1 = ds.episode(1)
    assert e1.complete and e1.n_ticks == 10 and e1.codec == codec
    assert e1.meta == EpisodeMeta(source="sim", conditions=FlightConditions(row=1), iteration=1,
                                  tags=("demo",), seed=1, config={"e": 1})
    assert e1.extra == {"outcome": "end_of_row", "distance_m": 11.0}
    df = ds.ticks()
    assert len(df) == 20 and len(ds) == 20
    for c in ("episode", "index", "timestamp", *STATE_NAMES, "command", "controlled_by",
              "pilot_command", "iteration"):
        assert c in df.columns
    row = df[(df.episode == 1) & (df["index"] == 3)].iloc[0]
    assert row["controlled_by"] == "pilot" and row["iteration"] == 1
    assert row["command"] == pytest.approx(-0.1) and row["pilot_command"] == pytest.approx(0.15)
    assert [row[n] for n in STATE_NAMES] == [3, 4, 5, 6, 7, 8]
    img = ds.image(1, 3)
    assert img.dtype == np.uint8 and img.shape == (48, 64, 3)
    if codec == "jpeg":
        assert np.abs(img.astype(int) - frame(3)).mean() < 4
    else:
        np.testing.assert_array_equal(img, frame(3))
    imgs = ds.episode_images(0)
    assert imgs.shape == (10, 48, 64, 3)
    if codec == "raw":
        assert isinstance(imgs, np.memmap)
    # The per-tick tables open with plain pandas.
    direct = pd.read_parquet(root / "ticks")
    assert len(direct) == 20


def test_reopen_appends_episodes(dataset: Path) -> None:
    with Recorder(dataset) as rec:
        eid = rec.begin_episode(EpisodeMeta(source="sim", iteration=2, tags=("dagger",)))
        assert eid == 2
        for i in range(4):
            rec.append(Tick(timestamp=float(i), image=frame(i, 24, 32), state=np.zeros(6),
                            command=0.0, controlled_by="pilot"))
        rec.end_episode()
    ds = FlightDataset(dataset)
    assert len(ds.episodes) == 3 and ds.episode(2).n_ticks == 4
    assert ds.image(2, 0).shape == (24, 32, 3)
    assert ds.ticks(episodes=[2])["iteration"].tolist() == [2, 2, 2, 2]


def test_select_filters(dataset: Path) -> None:
    ds = FlightDataset(dataset)
    pilot = ds.select(controlled_by="pilot")
    assert len(pilot) == 10 and all(i % 2 == 1 for _, i in pilot)
    assert {e for e, _ in ds.select(max_iteration=0)} == {0}
    assert ds.select(tags=["demo"]) == ds.select()
    assert ds.select(tags="nope") == []
    with pytest.raises(OrchardNavError):
        ds.select(controlled_by="robot")


def test_close_mid_episode_marks_incomplete(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with pytest.raises(RuntimeError), Recorder(root) as rec:
        rec.begin_episode(EpisodeMeta())
        rec.append(Tick(timestamp=0.0, image=frame(0), state=np.zeros(6), command=0.0,
                        controlled_by="agent"))
        raise RuntimeError("simulator died")
    ds = FlightDataset(root)
    assert ds.episode(0).status == "incomplete" and not ds.episode(0).complete
    assert ds.episode(0).n_ticks == 1


def test_bad_calls(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with Recorder(root) as rec:
        good = Tick(timestamp=1.0, image=frame(0), state=np.zeros(6), command=0.0,
                    controlled_by="agent")
        with pytest.raises(OrchardNavError, match="begin_episode"):
            rec.append(good)
        rec.begin_episode(EpisodeMeta())
        for bad, match in (({"image": np.zeros((4, 4), np.uint8)}, "H, W, 3"),
                           ({"image": frame(0).astype(np.float32)}, "uint8"),
                           ({"image": EncodedFrame(b"", 0, 64, "jpeg")}, "px a side"),
                           ({"state": np.zeros(5)}, "state"),
                           ({"state": np.full(6, math.nan)}, "state"),
                           ({"command": math.inf}, "command"),
                           ({"timestamp": math.nan}, "timestamp"),
                           ({"controlled_by": "robot"}, "controlled_by")):
            with pytest.raises(OrchardNavError, match=match):
                rec.append(good._replace(**bad))
        with pytest.raises(OrchardNavError, match="must be a Tick"):
            rec.append(tuple(good))  # type: ignore[arg-type]
        with pytest.raises(OrchardNavError, match="no extra_columns"):
            rec.append(good, extra={"heading": 1.0})
        rec.append(good)
        with pytest.raises(OrchardNavError, match="non-decreasing"):
            rec.append(good._replace(timestamp=0.5))
        with pytest.raises(OrchardNavError, match="another recorder"):
            Recorder(root)
        rec.end_episode()
    with pytest.raises(ValueError):
        EpisodeMeta(conditions={"preset": "mixed"})


def test_version_1_metadata_reads_as_conditions() -> None:
    v1 = {"source": "sim", "preset": "walnut", "row": 2, "season": "winter", "time_of_day": "noon",
          "weather": "cloudy", "speed": 0.8, "controller": "expert", "seed": 3, "iteration": 0}
    meta = EpisodeMeta.from_dict(v1)
    assert meta.conditions == FlightConditions(preset="walnut", row=2, season="winter", weather="cloudy",
                                               speed=0.8)
    real = EpisodeMeta.from_dict({"source": "rosbag", "preset": None, "row": None, "speed": None})
    assert real.conditions is None
    assert EpisodeMeta.from_dict(meta.to_dict()) == meta


def test_encoded_frames_are_stored_as_is_in_the_episodes_codec(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    png = codecs.encode(frame(1), "png")
    with Recorder(root, codec="png") as rec:
        rec.begin_episode(EpisodeMeta(), extra_columns=("heading",))
        rec.append(Tick(timestamp=0.0, image=frame(0), state=np.zeros(6), command=0.0,
                        controlled_by="pilot"))
        rec.append(Tick(timestamp=0.1, image=EncodedFrame(png, 48, 64, "png"),
                        state=np.zeros(6), command=0.2, controlled_by="agent",
                        pilot_command=0.3, iteration=4),
                   extra={"heading": 1.5})
        rec.end_episode()
    ds = FlightDataset(root)
    row = ds.ticks().iloc[1]
    assert row["controlled_by"] == "agent" and row["iteration"] == 4
    assert row["pilot_command"] == pytest.approx(0.3) and row["heading"] == 1.5
    start = int(row["frame_offset"])
    assert (root / "frames" / "000000.bin").read_bytes()[start:] == png
    np.testing.assert_array_equal(ds.image(0, 1), frame(1))


def test_encoded_frame_of_another_codec_writes_nothing(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    frames, journal = root / "frames" / "000000.bin", root / "journal" / "000000.bin"
    good = Tick(timestamp=0.0, image=frame(0), state=np.zeros(6), command=0.0,
                controlled_by="pilot")
    with Recorder(root, codec="raw") as rec:
        rec.begin_episode(EpisodeMeta())
        rec.append(good)
        sizes = frames.stat().st_size, journal.stat().st_size
        jpeg = EncodedFrame(codecs.encode(frame(1), "jpeg"), 48, 64, "jpeg")
        with pytest.raises(OrchardNavError, match="frame is 'jpeg', the episode is written "
                                                  "as 'raw'"):
            rec.append(good._replace(timestamp=1.0, image=jpeg))
        assert (frames.stat().st_size, journal.stat().st_size) == sizes
        assert rec.append(good._replace(timestamp=2.0, image=frame(2))) == 1
        rec.end_episode()
    ds = FlightDataset(root)
    assert ds.episode(0).complete and ds.episode(0).n_ticks == 2
    assert ds.ticks()["timestamp"].tolist() == [0.0, 2.0]
    np.testing.assert_array_equal(ds.image(0, 1), frame(2))


def test_wrong_image_shape_keeps_the_ticks_before_it(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with pytest.raises(OrchardNavError, match="H, W, 3"), Recorder(root) as rec:
        rec.begin_episode(EpisodeMeta())
        for i in range(3):
            rec.append(Tick(timestamp=float(i), image=frame(i), state=np.zeros(6),
                            command=0.0, controlled_by="agent"))
        try:
            rec.append(Tick(timestamp=3.0, image=np.zeros((48, 64), np.uint8),
                            state=np.zeros(6), command=0.0, controlled_by="agent"))
        finally:
            # While the recorder is still open, a reader sees the three whole ticks.
            live = FlightDataset(root)
            assert live.episode(0).status == "recording" and live.episode(0).n_ticks == 3
            assert live.image(0, 2).shape == (48, 64, 3)
    ds = FlightDataset(root)
    assert ds.episode(0).status == "incomplete" and ds.episode(0).n_ticks == 3
    assert ds.ticks()["timestamp"].tolist() == [0.0, 1.0, 2.0]
    for i in range(3):
        assert np.abs(ds.image(0, i).astype(int) - frame(i)).mean() < 4  # jpeg


def test_broken_datasets(tmp_path: Path, dataset: Path) -> None:
    with pytest.raises(OrchardNavError, match="no such dataset"):
        FlightDataset(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(OrchardNavError, match="not a flight dataset"):
        FlightDataset(tmp_path / "empty")
    (dataset / "ticks" / "000001.parquet").unlink()
    with pytest.raises(OrchardNavError, match="000001.parquet"):
        FlightDataset(dataset)
    header = dataset / "dataset.json"
    header.write_text(json.dumps({"format": "orchardnav-flight-dataset", "version": 99}))
    with pytest.raises(OrchardNavError, match="version"):
        FlightDataset(dataset)
