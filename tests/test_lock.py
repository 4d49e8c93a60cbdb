"""`orchardnav.lock`: one writer per folder; a second is refused naming the first; a dead
holder's lock is taken over; `holder` reads who writes without taking the lock."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.lock import LOCK_NAME, FolderLock, holder

HOLD = ("import sys, time; from orchardnav.lock import FolderLock; "
        "FolderLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(600)")


def _hold(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s lock (until killed)."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_the_holder_writes_its_pid_and_gives_the_lock_up(tmp_path) -> None:
    assert holder(tmp_path) is None  # no lock file: nobody writes
    with FolderLock(tmp_path, "run") as lock:
        assert lock.held and holder(tmp_path) == os.getpid()
        assert (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"
        assert lock.acquire() is lock  # taking it again is a no-op
    assert not lock.held and holder(tmp_path) is None
    assert (tmp_path / LOCK_NAME).is_file()  # the file stays; unlocked means nobody writes
    with FolderLock(tmp_path):  # free again
        pass


def test_a_second_writer_is_refused_naming_the_holder_and_changes_nothing(tmp_path) -> None:
    with FolderLock(tmp_path, "workdir"):
        before = os.stat(tmp_path / LOCK_NAME)
        with pytest.raises(OrchardNavError, match=rf"workdir is being written by process {os.getpid()}\b"):
            FolderLock(tmp_path, "workdir").acquire()  # another open file: flock conflicts in-process too
        after = os.stat(tmp_path / LOCK_NAME)
        assert (after.st_mtime_ns, after.st_size) == (before.st_mtime_ns, before.st_size)


def test_another_processs_lock_is_refused_and_a_killed_ones_taken_over(tmp_path) -> None:
    proc = _hold(tmp_path)
    try:
        assert holder(tmp_path) == proc.pid
        with pytest.raises(OrchardNavError, match=rf"process {proc.pid}\b"):
            FolderLock(tmp_path).acquire()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    # Its PID is still in the file, but the kernel dropped the lock with the process.
    assert (tmp_path / LOCK_NAME).read_text().strip() == str(proc.pid)
    assert holder(tmp_path) is None
    with FolderLock(tmp_path) as lock:
        assert lock.held and (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"


def test_holder_of_a_lock_without_a_pid_is_minus_one(tmp_path) -> None:
    (tmp_path / LOCK_NAME).write_text("garbage")
    fd = os.open(tmp_path / LOCK_NAME, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        assert holder(tmp_path) == -1
    finally:
        os.close(fd)


def test_a_folder_that_does_not_exist_cannot_be_locked(tmp_path) -> None:
    with pytest.raises(OrchardNavError, match="cannot lock this run"):
        FolderLock(tmp_path / "missing", "run").acquire()
    assert not (tmp_path / "missing").exists()
