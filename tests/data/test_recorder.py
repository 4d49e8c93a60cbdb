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
from orchardnav.errors import OrchardNavError
from orchardnav.keys import STATE_NAMES


@pytest.mark.parametrize("codec", ["raw", "png", "jpeg"])
def test_round_trip(tmp_path: Path, codec: str) -> None:
    root = tmp_path / "ds"
    record(root, episodes=2, ticks=10, codec=codec)
    ds = FlightDataset(root)
    assert [e.id for e in ds.episodes] == [0, 1]
    e1 = ds.episode(1)
    assert e1.complete and e1.n_ticks == 10 and e1.codec == codec
    assert e1.meta == EpisodeMeta(source="sim", preset="mixed", row=1, iteration=1,
                                  tags=("demo",), seed=1, speed=0.6, config={"e": 1})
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
            rec.append(timestamp=float(i), image=frame(i, 24, 32), state=np.zeros(6),
                       command=0.0, controlled_by="pilot")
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
        rec.append(timestamp=0.0, image=frame(0), state=np.zeros(6), command=0.0,
                   controlled_by="agent")
        raise RuntimeError("simulator died")
    ds = FlightDataset(root)
    assert ds.episode(0).status == "incomplete" and not ds.episode(0).complete
    assert ds.episode(0).n_ticks == 1


def test_bad_calls(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with Recorder(root) as rec:
        with pytest.raises(OrchardNavError, match="begin_episode"):
            rec.append(timestamp=0.0, image=frame(0), state=np.zeros(6), command=0.0,
                       controlled_by="agent")
        rec.begin_episode(EpisodeMeta())
        good = dict(timestamp=1.0, image=frame(0), state=np.zeros(6), command=0.0,
                    controlled_by="agent")
        for bad in ({"image": np.zeros((4, 4), np.uint8)}, {"state": np.zeros(5)},
                    {"state": np.full(6, math.nan)}, {"command": math.inf},
                    {"controlled_by": "robot"}):
            with pytest.raises(OrchardNavError):
                rec.append(**{**good, **bad})
        rec.append(**good)
        with pytest.raises(OrchardNavError, match="non-decreasing"):
            rec.append(**{**good, "timestamp": 0.5})
        with pytest.raises(OrchardNavError, match="another recorder"):
            Recorder(root)
        rec.end_episode()
    with pytest.raises(ValueError):
        EpisodeMeta(speed=-1.0)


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
