"""A recorder killed with SIGKILL mid-flight leaves a dataset that opens and keeps its ticks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from orchardnav.data import EpisodeMeta, FlightDataset, Recorder
from orchardnav.tick import Tick

CHILD = r"""
import os, sys, time
import numpy as np
from orchardnav.data import EpisodeMeta, Recorder
from orchardnav.tick import Tick
rec = Recorder(sys.argv[1], codec="jpeg")
rec.begin_episode(EpisodeMeta(source="sim", tags=("cut",)))
rng = np.random.default_rng(0)
i = 0
while True:
    img = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    rec.append(Tick(timestamp=i / 30, image=img, state=np.zeros(6), command=0.0,
                    controlled_by="agent"))
    i += 1
    with open(sys.argv[2] + ".tmp", "w") as f:
        f.write(str(i))
    os.replace(sys.argv[2] + ".tmp", sys.argv[2])
    time.sleep(1 / 30)
"""


def test_sigkill_mid_flight(tmp_path: Path) -> None:
    root, progress = tmp_path / "ds", tmp_path / "progress"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(root), str(progress)])
    try:
        deadline = time.monotonic() + 30
        while not (progress.exists() and int(progress.read_text()) >= 45):
            assert time.monotonic() < deadline, "the recording child never got going"
            time.sleep(0.05)
        time.sleep(0.3)  # mid-flight, between or inside writes
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        # Every append that returned before the kill (more than the last second's) is kept.
        returned = int(progress.read_text())
    finally:
        if proc.poll() is None:
            proc.kill()
    # Readable as it is, without any repair: the cut episode is incomplete.
    ds = FlightDataset(root)
    (ep,) = ds.episodes
    assert not ep.complete and ep.status == "recording"
    assert returned <= ep.n_ticks <= returned + 1
    assert ds.image(0, ep.n_ticks - 1).shape == (480, 640, 3)
    # The next recorder recovers it into a tick table and appends after it.
    with Recorder(root) as rec:
        assert rec.begin_episode(ds.episodes[0].meta) == 1
        rec.append(Tick(timestamp=0.0, image=np.zeros((480, 640, 3), np.uint8),
                        state=np.zeros(6), command=0.0, controlled_by="pilot"))
        rec.end_episode()
    ds2 = FlightDataset(root)
    assert ds2.episode(0).status == "incomplete" and ds2.episode(0).n_ticks == ep.n_ticks
    assert ds2.episode(1).complete
    assert not (root / "journal" / "000000.bin").exists()
    np.testing.assert_array_equal(ds2.ticks(episodes=[0])["index"], np.arange(ep.n_ticks))


def test_torn_last_record_is_dropped(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    rec = Recorder(root, codec="raw")
    rec.begin_episode(EpisodeMeta())
    for i in range(5):
        rec.append(Tick(timestamp=float(i), image=np.full((8, 8, 3), i, np.uint8),
                        state=np.zeros(6), command=0.0, controlled_by="agent"))
    # As if killed mid-write: the 5th record torn, the 4th tick's frame (192 B) cut short.
    journal = root / "journal" / "000000.bin"
    data = journal.read_bytes()
    journal.write_bytes(data[: len(data) - 10])
    os.truncate(root / "frames" / "000000.bin", 3 * 192 + 50)
    os.close(rec._frames_fd)
    os.close(rec._journal_fd)
    rec._episode = None
    rec.close()
    ds = FlightDataset(root)
    assert ds.episode(0).n_ticks == 3
    np.testing.assert_array_equal(ds.image(0, 2), np.full((8, 8, 3), 2, np.uint8))
