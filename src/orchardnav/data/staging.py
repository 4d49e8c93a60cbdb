"""Build a dataset in a temporary place and move it into place only when it is whole.

Imports and merges write into a fresh dataset beside the destination; a bad input aborts
before the destination is touched. A new destination is one ``rename``; appending moves the
episodes over one by one, each episode's metadata file last (it is what makes an episode
exist), so an interruption leaves at most invisible leftovers.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa

from orchardnav.data.reader import FlightDataset
from orchardnav.data.recorder import Recorder, episode_ids, lock_dataset, write_ticks_table
from orchardnav.data.schema import (
    DATASET_FILE,
    EPISODES_DIR,
    FRAMES_DIR,
    STATUS_INCOMPLETE,
    STATUS_RECORDING,
    TICKS_DIR,
    check_dataset_header,
    episode_name,
    read_json,
    write_json_atomic,
)
from orchardnav.errors import OrchardNavError
from orchardnav.paths import resolved_path, stored_path

log = logging.getLogger(__name__)


def same_path(path: str | Path) -> str:
    """``path`` as one spelling (absolute, links resolved), to compare where data came from."""
    return str(Path(path).resolve())


def episode_origins(root: str | Path, eid: int) -> set[tuple[str, int]]:
    """(dataset, episode id) pairs episode ``eid`` of dataset ``root`` was merged from, its
    ancestors' included (from its ``history``)."""
    doc = read_json(Path(root) / EPISODES_DIR / f"{episode_name(eid)}.json")
    out: set[tuple[str, int]] = set()
    for step in doc.get("history") or ():
        if isinstance(step, dict) and "from" in step and "episode" in step:
            out.add((same_path(resolved_path(step["from"], root)), int(step["episode"])))
    return out


def merged_origins(dst: str | Path) -> set[tuple[str, int]]:
    """`episode_origins` of every episode of ``dst`` (empty if ``dst`` is no dataset yet)."""
    dst = Path(dst)
    if not (dst / DATASET_FILE).is_file():
        return set()
    out: set[tuple[str, int]] = set()
    for eid in episode_ids(dst):
        out |= episode_origins(dst, eid)
    return out


def imported_sources(dst: str | Path, source: str, keys: Callable[[Any], Iterable[str]]) -> set[str]:
    """The source files or folders the ``source`` importer already brought into ``dst``.

    Args:
        dst: a dataset (or a path where none is yet: empty set).
        source: the episodes' ``meta.source`` (``neptune``, ``rosbag``).
        keys: an episode's `EpisodeInfo` → the paths it records for where it came from (in
            its ``meta.config`` or ``extra``).
    """
    dst = Path(dst)
    if not (dst / DATASET_FILE).is_file():
        return set()
    out: set[str] = set()
    for e in FlightDataset(dst).episodes:
        if e.meta.source == source:
            out.update(same_path(k) for k in keys(e) if k)
    return out


def check_destination(dst: Path, append: bool) -> None:
    """Refuse a destination that would be overwritten, or one that can't be appended to."""
    if dst.exists():
        if not dst.is_dir():
            raise OrchardNavError(f"{dst}: a file, not a dataset directory")
        if not append:
            raise OrchardNavError(f"{dst}: already exists; pass --append to add to it")
        check_dataset_header(dst)
    elif not dst.parent.is_dir():
        raise OrchardNavError(f"{dst.parent}: no such directory")


@contextlib.contextmanager
def staged(dst: str | Path, append: bool = False) -> Iterator[Path]:
    """Yield a temporary dataset path; on success its episodes end up in ``dst``.

    Args:
        dst: the destination dataset directory.
        append: add to an existing dataset at ``dst`` (else ``dst`` must not exist).

    On any exception the temporary dataset is deleted and ``dst`` is left as it was.
    """
    dst = Path(dst).absolute()
    check_destination(dst, append)
    # Beside ``dst``, at its depth: the relative paths in the episodes' history stay right when
    # the staged dataset is renamed into place.
    staging = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent))
    try:
        yield staging
        if not (staging / DATASET_FILE).exists():
            raise OrchardNavError(f"{dst}: nothing was imported")
        if dst.exists():
            add_episodes(dst, FlightDataset(staging), move=True, staged=True)
        else:
            os.rename(staging, dst)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def add_episodes(
    dst: str | Path,
    src: FlightDataset,
    move: bool = False,
    episodes: Iterable[int] | None = None,
    staged: bool = False,
) -> list[int]:
    """Add episodes of ``src`` to the dataset at ``dst``, renumbered after its own.

    Episodes still marked ``recording`` in ``src`` arrive as ``incomplete``.

    Args:
        dst: an existing dataset directory (its writer lock is taken meanwhile).
        src: the dataset to take episodes from.
        move: move the frame files instead of copying them (same file system only).
        episodes: ids in ``src`` (default all).
        staged: ``src`` is a temporary staging copy: its own path is not recorded in the history.

    Returns:
        The new ids in ``dst``, in the order of ``episodes``.
    """
    dst = Path(dst)
    check_dataset_header(dst)
    fd = lock_dataset(dst)
    try:
        ids = episode_ids(dst)
        next_id = (ids[-1] + 1) if ids else 0
        new_ids = []
        for eid in src.episode_ids if episodes is None else list(episodes):
            info = src.episode(eid)
            new, name = next_id, episode_name(next_id)
            next_id += 1
            doc = read_json(src.root / EPISODES_DIR / f"{episode_name(info.id)}.json")
            table = src.episode_table(info.id)
            table = table.set_column(
                table.schema.get_field_index("episode"), "episode",
                pa.array([new] * table.num_rows, pa.int32()),
            )
            frames_src = src.root / FRAMES_DIR / f"{episode_name(info.id)}.bin"
            frames_dst = dst / FRAMES_DIR / f"{name}.bin"
            tmp = frames_dst.with_name(f".{frames_dst.name}.tmp")
            if move:
                os.replace(frames_src, tmp)
            else:
                shutil.copyfile(frames_src, tmp)
            os.replace(tmp, frames_dst)
            write_ticks_table(table, dst / TICKS_DIR / f"{name}.parquet")
            doc["id"] = new
            doc["n_ticks"] = table.num_rows
            if doc.get("status") == STATUS_RECORDING:
                doc["status"] = STATUS_INCOMPLETE
            # History paths are stored relative to the dataset that holds them, so a dataset
            # (a workdir) can be moved: re-root the source's entries, then add this step.
            doc["history"] = [
                {**step, "from": stored_path(resolved_path(step["from"], src.root), dst)}
                if isinstance(step, dict) and "from" in step else step
                for step in doc.get("history") or ()
            ] + ([] if staged else [{"from": stored_path(src.root, dst), "episode": info.id,
                                     "unix": time.time()}])
            write_json_atomic(dst / EPISODES_DIR / f"{name}.json", doc)
            new_ids.append(new)
        return new_ids
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def merge_datasets(sources: Iterable[str | Path], dst: str | Path, append: bool = False) -> int:
    """Merge datasets into ``dst`` (built aside, moved into place at the end).

    Merging is idempotent per source: an episode already in ``dst`` (the history of one of
    ``dst``'s episodes names the same source dataset and episode id, or one the source episode
    was itself merged from) is skipped, so a source given twice, or merged again with
    ``append``, is added once.

    Returns:
        The number of episodes added to ``dst``.
    """
    datasets = [FlightDataset(s) for s in sources]
    if not datasets:
        raise OrchardNavError("merge: give at least one source dataset")
    dst = Path(dst).absolute()
    for ds in datasets:
        if ds.root.absolute() == dst:
            raise OrchardNavError(f"{dst}: is one of the sources; merge into a new dataset")
    have = merged_origins(dst) if append else set()
    added: list[int] = []
    with staged(dst, append=append) as tmp:
        Recorder(tmp).close()  # an empty dataset to fill
        for ds in datasets:
            root = same_path(ds.root)
            new = []
            for e in ds.episode_ids:
                origins = {(root, e)} | episode_origins(ds.root, e)
                if origins & have:
                    continue
                new.append(e)
                have |= origins  # the same source given twice, or a copy of it
            if len(new) < len(ds.episode_ids):
                log.info("%s: %d of its episodes are already in %s, skipped", ds.root,
                         len(ds.episode_ids) - len(new), dst)
            added += add_episodes(tmp, ds, move=False, episodes=new)
    return len(added)
