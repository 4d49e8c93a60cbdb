"""The journal: fixed-size tick records of an episode while it is being written.

``journal/NNNNNN.bin`` holds one packed little-endian record per tick, in tick order, each
naming where its frame lies in ``frames/NNNNNN.bin``. The recorder writes a tick's frame
before its record, so a record on disk always has its whole frame; a record torn by a crash
is recognised by its length, or by a frame reaching past the end of the frames file. When the
episode ends (or is recovered) the journal becomes the Parquet tick table and is deleted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from orchardnav.data.schema import CONTROLLERS, STATE_COLUMNS
from orchardnav.errors import OrchardNavError

BASE_RECORD_FIELDS: list[tuple[str, Any]] = [
    ("timestamp", "<f8"),
    ("state", "<f4", (len(STATE_COLUMNS),)),
    ("command", "<f4"),
    ("controlled_by", "u1"),
    ("pilot_command", "<f4"),
    ("iteration", "<i4"),
    ("frame_offset", "<u8"),
    ("frame_nbytes", "<u4"),
    ("frame_height", "<u2"),
    ("frame_width", "<u2"),
]
"""Journal record of one tick, little-endian, packed; extra float64 columns follow."""


def record_dtype(extra_columns: tuple[str, ...] = ()) -> np.dtype:
    """The journal's record dtype for an episode with ``extra_columns`` (float64 each)."""
    return np.dtype(BASE_RECORD_FIELDS + [(name, "<f8") for name in extra_columns])


def controller_code(controlled_by: str) -> int:
    """The journal's ``controlled_by`` byte: the index in ``CONTROLLERS``; else an error."""
    try:
        return CONTROLLERS.index(controlled_by)
    except ValueError:
        raise OrchardNavError(
            f"controlled_by must be one of {CONTROLLERS}, got {controlled_by!r}"
        ) from None


def read_journal(
    journal_path: Path, frames_path: Path, extra_columns: tuple[str, ...]
) -> np.ndarray:
    """Read the whole tick records of a journal whose frames are fully on disk.

    A record cut by a crash, or one whose frame extends past the end of the frames file,
    is dropped (with everything after it).

    Returns:
        Structured array (N,) of ``record_dtype(extra_columns)``.
    """
    dtype = record_dtype(extra_columns)
    try:
        raw = journal_path.read_bytes()
    except FileNotFoundError:
        return np.zeros(0, dtype=dtype)
    n = len(raw) // dtype.itemsize
    records = np.frombuffer(raw[: n * dtype.itemsize], dtype=dtype).copy()
    frames_size = frames_path.stat().st_size if frames_path.exists() else 0
    ends = records["frame_offset"].astype(np.int64) + records["frame_nbytes"].astype(np.int64)
    bad = np.nonzero(ends > frames_size)[0]
    if bad.size:
        records = records[: bad[0]]
    return records


def records_to_table(
    records: np.ndarray, episode_id: int, extra_columns: tuple[str, ...]
) -> pa.Table:
    """The per-tick Parquet table of an episode from its journal records."""
    n = len(records)
    cols: dict[str, pa.Array] = {
        "episode": pa.array(np.full(n, episode_id, dtype=np.int32)),
        "index": pa.array(np.arange(n, dtype=np.int32)),
        "timestamp": pa.array(records["timestamp"].astype(np.float64)),
    }
    for j, name in enumerate(STATE_COLUMNS):
        cols[name] = pa.array(records["state"][:, j].astype(np.float32))
    cols["command"] = pa.array(records["command"].astype(np.float32))
    names = np.asarray(CONTROLLERS, dtype=object)[records["controlled_by"].astype(np.int64)]
    cols["controlled_by"] = pa.array(names.tolist(), type=pa.string()).dictionary_encode()
    cols["pilot_command"] = pa.array(records["pilot_command"].astype(np.float32))
    cols["iteration"] = pa.array(records["iteration"].astype(np.int32))
    for name in ("frame_offset", "frame_nbytes", "frame_height", "frame_width"):
        cols[name] = pa.array(records[name])
    for name in extra_columns:
        cols[name] = pa.array(records[name].astype(np.float64))
    return pa.table(cols)
