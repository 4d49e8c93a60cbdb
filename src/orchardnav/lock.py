"""One writer per folder: an exclusive lock that dies with its holder.

A workdir, a training run folder or an evaluation output is written by one process at a time.
`FolderLock` takes an ``flock`` on ``<folder>/.writer.lock`` and writes its PID there. The kernel
drops the lock when the holder dies, however it dies, so a stale lock is simply taken over by
the next writer; readers never take it. (The flight dataset's recorder has its own lock,
``data.schema.LOCK_FILE``.)
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from types import TracebackType

from orchardnav.errors import OrchardNavError

LOCK_NAME = ".writer.lock"
"""The lock file inside a locked folder."""


class FolderLock:
    """Exclusive writer lock on ``folder`` (which must exist), as a context manager.

    Args:
        folder: the folder to lock.
        what: how the folder is named in the error a second writer gets (``workdir``, ``run``).
    """

    def __init__(self, folder: str | Path, what: str = "folder") -> None:
        self.folder = Path(folder)
        self.what = what
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock, or raise `OrchardNavError` naming the holder's PID; changes nothing then."""
        if self._fd is not None:
            return self
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OrchardNavError(f"{self.folder}: cannot lock this {self.what} ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise OrchardNavError(
                f"{self.folder}: this {self.what} is being written by process {holder} "
                f"(lock {self.path}); wait for it to end, or stop it, and run again"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Give the lock up (the file stays; an unlocked file means nobody writes)."""
        if self._fd is None:
            return
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self._fd is not None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()


def holder(folder: str | Path) -> int | None:
    """PID of the live process writing ``folder``, or None when nobody holds its lock."""
    path = Path(folder) / LOCK_NAME
    if not path.is_file():
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
        return int(text) if text.isdigit() else -1
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
