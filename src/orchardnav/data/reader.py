"""Read-only access to a flight dataset: episodes, the per-tick table, frames, filters."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from orchardnav.data import codec as codecs
from orchardnav.data.journal import read_journal, record_dtype, records_to_table
from orchardnav.data.recorder import episode_ids
from orchardnav.data.schema import (
    CODECS,
    CONTROLLERS,
    EPISODES_DIR,
    FRAMES_DIR,
    JOURNAL_DIR,
    STATUS_COMPLETE,
    STATUS_INCOMPLETE,
    STATUS_RECORDING,
    TICKS_DIR,
    EpisodeInfo,
    EpisodeMeta,
    check_dataset_header,
    episode_name,
    read_json,
)
from orchardnav.errors import OrchardNavError
from orchardnav.keys import STATE_NAMES


class FlightDataset:
    """A flight dataset opened for reading.

    Episodes still being recorded (or cut by a crash and not yet recovered) are read from
    their journal as they were when the dataset was opened, with ``complete=False``.

    Args:
        path: the dataset directory.

    Raises:
        OrchardNavError: the directory is missing, is not a flight dataset, or one of its
            episodes is broken (the message names the file).
    """

    def __init__(self, path: str | Path) -> None:
        self.root = Path(path)
        if self.root.exists() and not self.root.is_dir():
            raise OrchardNavError(f"{self.root}: a file, not a dataset directory")
        self.header = check_dataset_header(self.root)
        self._episodes: dict[int, EpisodeInfo] = {}
        self._journal_tables: dict[int, pa.Table] = {}
        self._tables: dict[int, pd.DataFrame] = {}
        self._frames: dict[int, np.ndarray] = {}
        for eid in episode_ids(self.root):
            self._episodes[eid] = self._load_info(eid)

    # -- episodes ----------------------------------------------------------------------------

    def _load_info(self, eid: int) -> EpisodeInfo:
        name = episode_name(eid)
        path = self.root / EPISODES_DIR / f"{name}.json"
        doc = read_json(path)
        try:
            status = doc["status"]
            codec = doc["codec"]
            extra_columns = tuple(doc.get("extra_columns", ()))
            meta = EpisodeMeta.from_dict(doc["meta"])
        except (KeyError, TypeError) as exc:
            raise OrchardNavError(f"{path}: broken episode metadata ({exc})") from exc
        if codec not in CODECS:
            raise OrchardNavError(f"{path}: unknown frame codec {codec!r}")
        frames = self.root / FRAMES_DIR / f"{name}.bin"
        if status == STATUS_RECORDING:
            records = read_journal(self.root / JOURNAL_DIR / f"{name}.bin", frames,
                                   extra_columns)
            self._journal_tables[eid] = records_to_table(records, eid, extra_columns)
            n_ticks = len(records)
        elif status in (STATUS_COMPLETE, STATUS_INCOMPLETE):
            n_ticks = doc.get("n_ticks")
            if not isinstance(n_ticks, int) or n_ticks < 0:
                raise OrchardNavError(f"{path}: bad n_ticks {n_ticks!r}")
            for p in (self.root / TICKS_DIR / f"{name}.parquet", frames):
                if not p.is_file():
                    raise OrchardNavError(f"{p}: missing (episode {eid})")
        else:
            raise OrchardNavError(f"{path}: unknown status {status!r}")
        return EpisodeInfo(
            id=eid,
            meta=meta,
            n_ticks=n_ticks,
            complete=status == STATUS_COMPLETE,
            status=status,
            codec=codec,
            extra=dict(doc.get("extra") or {}),
            extra_columns=extra_columns,
        )

    @property
    def episodes(self) -> list[EpisodeInfo]:
        """All episodes, by ascending id."""
        return list(self._episodes.values())

    @property
    def episode_ids(self) -> list[int]:
        """All episode ids, ascending."""
        return list(self._episodes)

    def episode(self, episode_id: int) -> EpisodeInfo:
        """One episode's info; an unknown id is an ``OrchardNavError``."""
        try:
            return self._episodes[int(episode_id)]
        except KeyError:
            raise OrchardNavError(
                f"{self.root}: no episode {episode_id} (have {self.episode_ids})"
            ) from None

    def __len__(self) -> int:
        """Total number of ticks."""
        return sum(e.n_ticks for e in self._episodes.values())

    def __iter__(self) -> Iterator[EpisodeInfo]:
        return iter(self.episodes)

    def __repr__(self) -> str:
        n = len(self._episodes)
        return f"FlightDataset({str(self.root)!r}, episodes={n}, ticks={len(self)})"

    def fingerprint(self, episode_id: int) -> str:
        """A short hash that changes whenever the episode's ticks or frames change."""
        info = self.episode(episode_id)
        frames = self.root / FRAMES_DIR / f"{episode_name(info.id)}.bin"
        st = frames.stat()
        key = f"{info.id}:{info.status}:{info.n_ticks}:{st.st_size}:{st.st_mtime_ns}:{info.codec}"
        return hashlib.sha1(key.encode()).hexdigest()[:16]

    # -- ticks -------------------------------------------------------------------------------

    def episode_table(self, episode_id: int) -> pa.Table:
        """One episode's per-tick table as Arrow (the Parquet file, or the journal's)."""
        info = self.episode(episode_id)
        if info.id in self._journal_tables:
            return self._journal_tables[info.id]
        path = self.root / TICKS_DIR / f"{episode_name(info.id)}.parquet"
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise OrchardNavError(f"{path}: not a readable Parquet table ({exc})") from exc
        if table.num_rows != info.n_ticks:
            raise OrchardNavError(
                f"{path}: {table.num_rows} rows, episode metadata says {info.n_ticks}"
            )
        return table

    def episode_ticks(self, episode_id: int) -> pd.DataFrame:
        """One episode's per-tick table (see ``ticks``)."""
        info = self.episode(episode_id)
        if info.id in self._tables:
            return self._tables[info.id]
        df = self.episode_table(info.id).to_pandas()
        df["controlled_by"] = pd.Categorical(df["controlled_by"].astype(str),
                                             categories=list(CONTROLLERS))
        frames = self.root / FRAMES_DIR / f"{episode_name(info.id)}.bin"
        if len(df):
            end = int(df["frame_offset"].iloc[-1]) + int(df["frame_nbytes"].iloc[-1])
            if frames.stat().st_size < end:
                raise OrchardNavError(
                    f"{frames}: {frames.stat().st_size} bytes, the ticks need {end}"
                )
        self._tables[info.id] = df
        return df

    def ticks(self, episodes: Iterable[int] | None = None) -> pd.DataFrame:
        """The per-tick table: one row per tick of the chosen episodes (default all).

        Columns: ``episode``, ``index`` (tick index in its episode), ``timestamp`` (s),
        the state as ``STATE_NAMES`` (rad, m/s, rad/s, m; body FLU), ``command``
        (normalised yaw rate, + turns left), ``controlled_by`` (``agent``/``pilot``),
        ``pilot_command`` (NaN when unknown), ``iteration``, the frame's location
        (``frame_offset``, ``frame_nbytes``, ``frame_height``, ``frame_width``) and any
        extra columns (NaN in episodes without them).
        """
        ids = self.episode_ids if episodes is None else [self.episode(e).id for e in episodes]
        frames = [self.episode_ticks(e) for e in ids]
        if not frames:
            frames = [records_to_table(np.zeros(0, record_dtype()), 0, ()).to_pandas()]
        df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0].copy()
        df["controlled_by"] = pd.Categorical(df["controlled_by"].astype(str),
                                             categories=list(CONTROLLERS))
        return df

    def states(self, episode_id: int) -> np.ndarray:
        """One episode's states, float32 (N, 6) as ``STATE_NAMES``."""
        return self.episode_ticks(episode_id)[list(STATE_NAMES)].to_numpy(np.float32)

    # -- frames ------------------------------------------------------------------------------

    def _frames_map(self, eid: int) -> np.ndarray:
        mm = self._frames.get(eid)
        if mm is None:
            path = self.root / FRAMES_DIR / f"{episode_name(eid)}.bin"
            size = path.stat().st_size
            mm = np.zeros(0, np.uint8) if size == 0 else np.memmap(path, np.uint8, "r")
            self._frames[eid] = mm
        return mm

    def frame_bytes(self, episode_id: int, index: int) -> tuple[memoryview, int, int]:
        """One frame's encoded bytes and its (height, width), px."""
        df = self.episode_ticks(episode_id)
        info = self.episode(episode_id)
        if not 0 <= index < len(df):
            raise OrchardNavError(
                f"episode {info.id}: tick {index} out of range 0..{len(df) - 1}"
            )
        off = int(df["frame_offset"].iat[index])
        n = int(df["frame_nbytes"].iat[index])
        h, w = int(df["frame_height"].iat[index]), int(df["frame_width"].iat[index])
        return memoryview(self._frames_map(info.id)[off : off + n]), h, w

    def image(self, episode_id: int, index: int) -> np.ndarray:
        """One camera frame, uint8 (H, W, 3) RGB."""
        data, h, w = self.frame_bytes(episode_id, index)
        info = self.episode(episode_id)
        try:
            return codecs.decode(data, info.codec, h, w)
        except OrchardNavError as exc:
            raise OrchardNavError(f"episode {info.id} tick {index}: {exc}") from exc
        except Exception as exc:  # a corrupt JPEG/PNG raises Pillow's own errors
            raise OrchardNavError(
                f"episode {info.id} tick {index}: frame does not decode ({exc})"
            ) from exc

    def iter_images(self, episode_id: int) -> Iterator[np.ndarray]:
        """One episode's frames in order, each uint8 (H, W, 3), decoded one at a time."""
        for i in range(self.episode(episode_id).n_ticks):
            yield self.image(episode_id, i)

    def episode_images(self, episode_id: int) -> np.ndarray:
        """All frames of an episode, uint8 (N, H, W, 3).

        A ``raw`` episode with one frame size is returned as a read-only memory map;
        other codecs are decoded into memory. Frames of different sizes are an error.
        """
        info = self.episode(episode_id)
        df = self.episode_ticks(info.id)
        if len(df) == 0:
            return np.zeros((0, 0, 0, 3), np.uint8)
        hs, ws = df["frame_height"].to_numpy(), df["frame_width"].to_numpy()
        if (hs != hs[0]).any() or (ws != ws[0]).any():
            raise OrchardNavError(
                f"episode {info.id}: frames of several sizes; read them with image()"
            )
        h, w = int(hs[0]), int(ws[0])
        offsets = df["frame_offset"].to_numpy(np.int64)
        if info.codec == "raw" and np.array_equal(offsets, np.arange(len(df)) * h * w * 3):
            mm = self._frames_map(info.id)
            return mm[: len(df) * h * w * 3].reshape(len(df), h, w, 3)
        out = np.empty((len(df), h, w, 3), np.uint8)
        for i in range(len(df)):
            out[i] = self.image(info.id, i)
        return out

    # -- filters -----------------------------------------------------------------------------

    def select(
        self,
        controlled_by: str | None = None,
        max_iteration: int | None = None,
        min_iteration: int | None = None,
        tags: Sequence[str] | str | None = None,
        episodes: Iterable[int] | None = None,
        complete: bool | None = None,
        source: str | None = None,
    ) -> list[tuple[int, int]]:
        """Ticks that pass every filter given, as ``(episode_id, tick_index)`` in order.

        Args:
            controlled_by: keep ticks flown by ``"agent"`` or by ``"pilot"``.
            max_iteration: keep ticks collected in imitation iteration ≤ this.
            min_iteration: keep ticks collected in imitation iteration ≥ this.
            tags: keep episodes carrying all of these tags.
            episodes: keep only these episode ids.
            complete: keep only complete (True) or only cut (False) episodes.
            source: keep episodes from this source (``sim``, ``neptune``, ``rosbag``).
        """
        idx = self.select_mask(controlled_by, max_iteration, min_iteration, tags, episodes,
                               complete, source)
        return [(eid, int(i)) for eid, ii in idx for i in ii]

    def select_mask(
        self,
        controlled_by: str | None = None,
        max_iteration: int | None = None,
        min_iteration: int | None = None,
        tags: Sequence[str] | str | None = None,
        episodes: Iterable[int] | None = None,
        complete: bool | None = None,
        source: str | None = None,
    ) -> list[tuple[int, np.ndarray]]:
        """Like ``select``, as ``(episode_id, tick indices (K,) int64)`` per episode kept."""
        if controlled_by is not None and controlled_by not in CONTROLLERS:
            raise OrchardNavError(
                f"controlled_by must be one of {CONTROLLERS} or None, got {controlled_by!r}"
            )
        want_tags = {tags} if isinstance(tags, str) else set(tags or ())
        ids = self.episode_ids if episodes is None else [self.episode(e).id for e in episodes]
        out = []
        for eid in ids:
            info = self._episodes[eid]
            if want_tags and not want_tags <= set(info.meta.tags):
                continue
            if complete is not None and info.complete != complete:
                continue
            if source is not None and info.meta.source != source:
                continue
            df = self.episode_ticks(eid)
            mask = np.ones(len(df), bool)
            if controlled_by is not None:
                mask &= (df["controlled_by"] == controlled_by).to_numpy()
            it = df["iteration"].to_numpy()
            if max_iteration is not None:
                mask &= it <= max_iteration
            if min_iteration is not None:
                mask &= it >= min_iteration
            out.append((eid, np.nonzero(mask)[0].astype(np.int64)))
        return out

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_frames"] = {}  # memory maps are reopened in the receiving process
        return state
