"""Frames resized once for training, kept as memory-mapped uint8 arrays in the dataset.

``cache/rgb{size}/000007.u8`` holds episode 7's frames as uint8 (N, 3, size, size) (channel
first, ready for torch); ``000007.json`` beside it records the episode fingerprint it was
built from, so an episode that changed (or grew while recording) is rebuilt. Deleting the
cache folder is always safe.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from orchardnav.data.reader import FlightDataset
from orchardnav.data.schema import CACHE_DIR, episode_name
from orchardnav.errors import OrchardNavError
from orchardnav.progress import progress_bar

log = logging.getLogger(__name__)


def resize_frame(image: np.ndarray, size: int) -> np.ndarray:
    """Resize a frame to a square, channel first.

    The whole frame is scaled to ``size``×``size`` (no crop: 640×480 is squeezed as in the
    paper's 128×128 network input), bilinear with antialiasing.

    Args:
        image: uint8 (H, W, 3) RGB.
        size: output side, px.

    Returns:
        uint8 (3, size, size).
    """
    if not (image.flags.writeable and image.flags.c_contiguous):
        image = np.array(image)  # torch wants a writable array (decoded frames are not)
    x = torch.from_numpy(image).permute(2, 0, 1)[None]  # (1, 3, H, W)
    if x.shape[-2:] == (size, size):
        return x[0].contiguous().numpy()
    y = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True,
                      align_corners=False)  # (1, 3, size, size) uint8
    return y[0].contiguous().numpy()


class FrameCache:
    """Resized frames of a dataset's episodes, built on demand and reused.

    Args:
        ds: the dataset.
        size: side of the square frames, px.
        cache_dir: where to keep them (default ``<dataset>/cache``).
        progress: show a progress bar while building.
    """

    def __init__(
        self,
        ds: FlightDataset,
        size: int = 128,
        cache_dir: str | Path | None = None,
        progress: bool = True,
    ) -> None:
        if not isinstance(size, int) or not 8 <= size <= 4096:
            raise OrchardNavError(f"size must be an int in 8..4096 px, got {size!r}")
        self.ds = ds
        self.size = size
        base = Path(cache_dir) if cache_dir is not None else ds.root / CACHE_DIR
        self.dir = base / f"rgb{size}"
        self.progress = progress
        self._maps: dict[int, np.ndarray] = {}

    def _paths(self, eid: int) -> tuple[Path, Path]:
        name = episode_name(eid)
        return self.dir / f"{name}.u8", self.dir / f"{name}.json"

    def is_fresh(self, eid: int) -> bool:
        """True when episode ``eid``'s cache matches the episode as it is now."""
        data, meta = self._paths(eid)
        if not (data.is_file() and meta.is_file()):
            return False
        try:
            doc = json.loads(meta.read_text())
        except (OSError, ValueError):
            return False
        n = self.ds.episode(eid).n_ticks
        return (doc.get("fingerprint") == self.ds.fingerprint(eid) and doc.get("n") == n
                and data.stat().st_size == n * 3 * self.size * self.size)

    def ensure(self, episodes: Iterable[int] | None = None) -> None:
        """Build the cache of every listed episode (default all) that is missing or stale."""
        ids = self.ds.episode_ids if episodes is None else list(episodes)
        todo = [e for e in ids if not self.is_fresh(e)]
        if not todo:
            return
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OrchardNavError(f"{self.dir}: cannot create the frame cache ({exc})") from exc
        total = sum(self.ds.episode(e).n_ticks for e in todo)
        log.info("resizing %d frames of %d episodes to %d px", total, len(todo), self.size)
        with (
            progress_bar(total=total, desc=f"cache {self.size}px", unit="frame",
                 disable=not self.progress) as bar,
            ThreadPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool,
        ):
            for eid in todo:
                self._build(eid, pool, bar)

    def _build(self, eid: int, pool: ThreadPoolExecutor, bar: Any) -> None:
        data, meta = self._paths(eid)
        n, s = self.ds.episode(eid).n_ticks, self.size
        fingerprint = self.ds.fingerprint(eid)
        self._maps.pop(eid, None)
        tmp = data.with_name(f".{data.name}.tmp")
        if n == 0:
            tmp.write_bytes(b"")
        else:
            arr = np.memmap(tmp, dtype=np.uint8, mode="w+", shape=(n, 3, s, s))

            def work(i: int) -> None:
                arr[i] = resize_frame(self.ds.image(eid, i), s)

            for _ in pool.map(work, range(n)):
                bar.update(1)
            arr.flush()
            del arr
        os.replace(tmp, data)
        meta.write_text(json.dumps({"fingerprint": fingerprint, "n": n, "size": s}))

    def frames(self, eid: int) -> np.ndarray:
        """Episode ``eid``'s resized frames, read-only uint8 (N, 3, size, size)."""
        mm = self._maps.get(eid)
        if mm is None:
            if not self.is_fresh(eid):
                self.ensure([eid])
            n, s = self.ds.episode(eid).n_ticks, self.size
            data, _ = self._paths(eid)
            if n == 0:
                mm = np.zeros((0, 3, s, s), np.uint8)
            else:
                mm = np.memmap(data, dtype=np.uint8, mode="r", shape=(n, 3, s, s))
            self._maps[eid] = mm
        return mm

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_maps"] = {}  # memory maps are reopened in the receiving process
        return state
