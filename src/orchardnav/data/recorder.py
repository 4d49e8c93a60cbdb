"""Append-only, crash-safe recorder of flight episodes.

Every tick is written straight to the operating system (its frame, then its fixed-size
journal record), so a recorder killed at any moment, SIGKILL included, loses at most the tick
being written; ``fsync`` every ``fsync_interval_s`` bounds what a power cut can lose. The
per-tick Parquet table is written when the episode ends, or by the next recorder that opens
the dataset after a cut (the episode is then marked ``incomplete``).
"""

from __future__ import annotations

import fcntl
import math
import os
import time
import warnings
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from orchardnav.data import codec as codecs
from orchardnav.data.journal import controller_code, read_journal, record_dtype, records_to_table
from orchardnav.data.schema import (
    CODECS,
    DATASET_FILE,
    EPISODES_DIR,
    FRAMES_DIR,
    JOURNAL_DIR,
    LOCK_FILE,
    RESERVED_COLUMNS,
    STATUS_COMPLETE,
    STATUS_INCOMPLETE,
    STATUS_RECORDING,
    TICKS_DIR,
    EpisodeMeta,
    check_dataset_header,
    episode_name,
    new_dataset_header,
    read_json,
    write_json_atomic,
)
from orchardnav.errors import OrchardNavError
from orchardnav.keys import STATE_DIM
from orchardnav.tick import EncodedFrame, Tick


def write_ticks_table(table: pa.Table, path: Path) -> None:
    """Write a Parquet table atomically (temporary file, fsync, rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp, compression="zstd")
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _create_dataset(root: Path) -> None:
    if root.exists() and not root.is_dir():
        raise OrchardNavError(f"{root}: exists and is not a directory")
    if root.is_dir() and any(root.iterdir()) and not (root / DATASET_FILE).exists():
        raise OrchardNavError(f"{root}: directory is not empty and not a flight dataset")
    for sub in (EPISODES_DIR, TICKS_DIR, FRAMES_DIR, JOURNAL_DIR):
        (root / sub).mkdir(parents=True, exist_ok=True)
    if not (root / DATASET_FILE).exists():
        write_json_atomic(root / DATASET_FILE, new_dataset_header())


def lock_dataset(root: Path) -> int:
    """Take the dataset's writer lock (released when the process dies); returns the fd."""
    fd = os.open(root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise OrchardNavError(f"{root}: another recorder has this dataset open") from None
    return fd


def recover_episode(root: Path, episode_id: int) -> None:
    """Turn a cut episode's journal into its tick table and mark it ``incomplete``.

    The frames file is truncated to the last whole tick. Needs the writer lock.
    """
    name = episode_name(episode_id)
    meta_path = root / EPISODES_DIR / f"{name}.json"
    doc = read_json(meta_path)
    journal = root / JOURNAL_DIR / f"{name}.bin"
    frames = root / FRAMES_DIR / f"{name}.bin"
    extra_columns = tuple(doc.get("extra_columns", ()))
    records = read_journal(journal, frames, extra_columns)
    end = int(records["frame_offset"][-1] + records["frame_nbytes"][-1]) if len(records) else 0
    if frames.exists() and frames.stat().st_size > end:
        os.truncate(frames, end)
    elif not frames.exists():
        frames.touch()
    write_ticks_table(records_to_table(records, episode_id, extra_columns),
                      root / TICKS_DIR / f"{name}.parquet")
    doc["status"] = STATUS_INCOMPLETE
    doc["n_ticks"] = len(records)
    write_json_atomic(meta_path, doc)
    journal.unlink(missing_ok=True)


def episode_ids(root: Path) -> list[int]:
    """Ids of the episodes whose metadata file exists, ascending."""
    ids = []
    for p in (root / EPISODES_DIR).glob("*.json"):
        if p.stem.isdigit():
            ids.append(int(p.stem))
    return sorted(ids)


class Recorder:
    """Records episodes into a flight dataset directory, creating or appending to it.

    One recorder at a time holds a dataset (a file lock, released if the process dies).
    Opening a dataset whose last recorder died mid-flight recovers the cut episode first.

    Args:
        path: the dataset directory (created when missing).
        codec: frame codec for new episodes: ``jpeg`` (default), ``png`` or ``raw``.
        jpeg_quality: JPEG quality, 1–95.
        fsync_interval_s: flush to stable storage at most this often, s; ``None`` never
            (a killed process still loses nothing: every tick is handed to the OS at once).

    Example:
        >>> with Recorder("runs/ds") as rec:  # doctest: +SKIP
        ...     rec.begin_episode(EpisodeMeta.simulated(FlightConditions()))
        ...     rec.append(Tick(timestamp=0.0, image=img, state=s, command=0.1,
        ...                     controlled_by="agent"))
        ...     rec.end_episode(extra={"outcome": "end_of_row"})
    """

    def __init__(
        self,
        path: str | Path,
        codec: str = "jpeg",
        jpeg_quality: int = codecs.JPEG_QUALITY,
        fsync_interval_s: float | None = 1.0,
    ) -> None:
        if codec not in CODECS:
            raise OrchardNavError(f"codec must be one of {CODECS}, got {codec!r}")
        if not 1 <= jpeg_quality <= 95:
            raise OrchardNavError(f"jpeg_quality must be in 1..95, got {jpeg_quality}")
        if fsync_interval_s is not None and fsync_interval_s < 0:
            raise OrchardNavError(f"fsync_interval_s must be ≥ 0 or None, got {fsync_interval_s}")
        self.root = Path(path)
        self.codec = codec
        self.jpeg_quality = jpeg_quality
        self.fsync_interval_s = fsync_interval_s
        _create_dataset(self.root)
        check_dataset_header(self.root)
        self._lock_fd: int | None = lock_dataset(self.root)
        self._episode: int | None = None
        self._recover()
        ids = episode_ids(self.root)
        self._next_id = (ids[-1] + 1) if ids else 0

    # -- lifecycle -------------------------------------------------------------------------

    def _recover(self) -> None:
        for eid in episode_ids(self.root):
            name = episode_name(eid)
            doc = read_json(self.root / EPISODES_DIR / f"{name}.json")
            if doc.get("status") == STATUS_RECORDING:
                recover_episode(self.root, eid)
            else:
                (self.root / JOURNAL_DIR / f"{name}.bin").unlink(missing_ok=True)

    def close(self) -> None:
        """Release the dataset; an episode still open is kept and marked ``incomplete``."""
        if self._episode is not None:
            # Closed (or unwound by an exception) mid-flight: the episode was cut.
            self._finish(STATUS_INCOMPLETE, {})
        if self._lock_fd is not None:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_lock_fd", None) is not None:
            try:
                self.close()
            except Exception as exc:  # never raise from a finaliser
                warnings.warn(f"Recorder: closing failed: {exc}", stacklevel=1)

    @property
    def episode_codec(self) -> str | None:
        """Frame codec of the open episode, or ``None``."""
        return self._episode_codec if self._episode is not None else None

    @property
    def episode_id(self) -> int | None:
        """Id of the episode being recorded, or ``None``."""
        return self._episode

    # -- episodes --------------------------------------------------------------------------

    def begin_episode(
        self,
        meta: EpisodeMeta,
        extra_columns: tuple[str, ...] = (),
        codec: str | None = None,
    ) -> int:
        """Start an episode.

        Args:
            meta: how the flight is flown.
            extra_columns: names of per-tick float64 columns beyond the standard ones
                (given to ``append`` as ``extra``).
            codec: frame codec of this episode (default: the recorder's).

        Returns:
            The new episode's id.
        """
        if self._lock_fd is None:
            raise OrchardNavError(f"{self.root}: recorder is closed")
        if self._episode is not None:
            raise OrchardNavError(
                f"episode {self._episode} is still open; call end_episode() first"
            )
        if not isinstance(meta, EpisodeMeta):
            raise OrchardNavError(f"meta must be an EpisodeMeta, got {type(meta).__name__}")
        extra_columns = tuple(extra_columns)
        bad = [c for c in extra_columns if c in RESERVED_COLUMNS or not c.isidentifier()]
        if bad or len(set(extra_columns)) != len(extra_columns):
            raise OrchardNavError(
                f"extra_columns must be distinct identifiers not among the standard columns, "
                f"got {list(extra_columns)}"
            )
        codec = self.codec if codec is None else codec
        if codec not in CODECS:
            raise OrchardNavError(f"codec must be one of {CODECS}, got {codec!r}")
        self._episode_codec = codec
        eid = self._next_id
        name = episode_name(eid)
        self._dtype = record_dtype(extra_columns)
        self._extra_columns = extra_columns
        self._meta = meta
        self._frames_fd = os.open(
            self.root / FRAMES_DIR / f"{name}.bin", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644
        )
        self._journal_fd = os.open(
            self.root / JOURNAL_DIR / f"{name}.bin", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644
        )
        self._doc: dict[str, Any] = {
            "id": eid,
            "status": STATUS_RECORDING,
            "codec": codec,
            "extra_columns": list(extra_columns),
            "n_ticks": None,
            "meta": meta.to_dict(),
            "extra": {},
            "created_unix": time.time(),
        }
        write_json_atomic(self.root / EPISODES_DIR / f"{name}.json", self._doc)
        self._offset = 0
        self._n = 0
        self._last_t = -math.inf
        self._last_sync = time.monotonic()
        self._record = np.zeros(1, dtype=self._dtype)
        self._episode = eid
        self._next_id += 1
        return eid

    def append(self, tick: Tick, extra: dict[str, float] | None = None) -> int:
        """Record one tick.

        An array frame is encoded with the episode's codec; an `EncodedFrame` is stored as it
        is and must be in the episode's codec. A tick that is refused writes nothing.

        Args:
            tick: the tick (`orchardnav.tick.Tick`): a finite timestamp, not before the
                previous tick's; a finite state (6,); a finite command; ``controlled_by``
                ``"agent"`` or ``"pilot"``; ``iteration`` None for the episode's.
            extra: values of the episode's ``extra_columns`` (missing ones are NaN).

        Returns:
            The tick's index in the episode.
        """
        if self._episode is None:
            raise OrchardNavError("no open episode; call begin_episode() first")
        if not isinstance(tick, Tick):
            raise OrchardNavError(f"tick must be a Tick, got {type(tick).__name__}")
        if isinstance(tick.image, EncodedFrame):
            frame = tick.image
            if frame.codec != self._episode_codec:
                raise OrchardNavError(
                    f"frame is {frame.codec!r}, the episode is written as "
                    f"{self._episode_codec!r}"
                )
            height, width = int(frame.height), int(frame.width)
            if not (1 <= height <= 65535 and 1 <= width <= 65535):
                raise OrchardNavError(f"frame must be 1..65535 px a side, got {height}×{width}")
            data = bytes(frame.data)
        else:
            image = codecs.check_frame(tick.image)
            height, width = image.shape[0], image.shape[1]
            data = codecs.encode(image, self._episode_codec, self.jpeg_quality)
        self._fill_record(tick, extra, len(data), height, width)
        # Frame first, record second: a record on disk always has its whole frame before it.
        _write_all(self._frames_fd, data)
        _write_all(self._journal_fd, self._record.tobytes())
        self._offset += len(data)
        self._last_t = float(tick.timestamp)
        self._n += 1
        if self.fsync_interval_s is not None:
            now = time.monotonic()
            if now - self._last_sync >= self.fsync_interval_s:
                os.fsync(self._frames_fd)
                os.fsync(self._journal_fd)
                self._last_sync = now
        return self._n - 1

    def _fill_record(
        self,
        tick: Tick,
        extra: dict[str, float] | None,
        frame_nbytes: int,
        height: int,
        width: int,
    ) -> None:
        """Check a tick and put it in the journal record buffer; writes nothing to disk."""
        state = np.asarray(tick.state, dtype=np.float32)
        if state.shape != (STATE_DIM,) or not np.all(np.isfinite(state)):
            raise OrchardNavError(f"state must be {STATE_DIM} finite values, got {state!r}")
        command = float(tick.command)
        if not math.isfinite(command):
            raise OrchardNavError(f"command must be finite, got {command!r}")
        timestamp = float(tick.timestamp)
        if not math.isfinite(timestamp) or timestamp < self._last_t:
            raise OrchardNavError(
                f"timestamp must be finite and non-decreasing, got {timestamp!r} after "
                f"{self._last_t!r}"
            )
        r = self._record
        r["timestamp"] = timestamp
        r["state"] = state
        r["command"] = command
        r["controlled_by"] = controller_code(tick.controlled_by)
        r["pilot_command"] = tick.pilot_command
        r["iteration"] = self._meta.iteration if tick.iteration is None else int(tick.iteration)
        r["frame_offset"] = self._offset
        r["frame_nbytes"] = frame_nbytes
        r["frame_height"], r["frame_width"] = height, width
        if self._extra_columns:
            extra = extra or {}
            unknown = set(extra) - set(self._extra_columns)
            if unknown:
                raise OrchardNavError(f"extra has unknown columns {sorted(unknown)}")
            for name in self._extra_columns:
                r[name] = extra.get(name, math.nan)
        elif extra:
            raise OrchardNavError(f"extra given but the episode has no extra_columns: {extra}")

    def end_episode(self, extra: dict[str, Any] | None = None) -> int:
        """Close the open episode: write its tick table, mark it complete.

        Args:
            extra: JSON-safe metadata to keep with it (``outcome``, ``distance_m``, …).

        Returns:
            The number of ticks recorded.
        """
        if self._episode is None:
            raise OrchardNavError("no open episode to end")
        return self._finish(STATUS_COMPLETE, dict(extra or {}))

    def _finish(self, status: str, extra: dict[str, Any]) -> int:
        assert self._episode is not None
        eid, name = self._episode, episode_name(self._episode)
        os.fsync(self._frames_fd)
        os.close(self._frames_fd)
        os.fsync(self._journal_fd)
        os.close(self._journal_fd)
        journal = self.root / JOURNAL_DIR / f"{name}.bin"
        records = read_journal(journal, self.root / FRAMES_DIR / f"{name}.bin",
                               self._extra_columns)
        write_ticks_table(records_to_table(records, eid, self._extra_columns),
                          self.root / TICKS_DIR / f"{name}.parquet")
        self._doc.update(status=status, n_ticks=len(records), extra=extra,
                         ended_unix=time.time())
        try:
            write_json_atomic(self.root / EPISODES_DIR / f"{name}.json", self._doc)
        except (TypeError, ValueError) as exc:
            self._doc["extra"] = {}
            write_json_atomic(self.root / EPISODES_DIR / f"{name}.json", self._doc)
            self._episode = None
            journal.unlink(missing_ok=True)
            raise OrchardNavError(f"end_episode extra must be JSON-safe: {exc}") from exc
        journal.unlink(missing_ok=True)
        self._episode = None
        return len(records)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]
