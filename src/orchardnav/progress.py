"""Progress bars that behave on a terminal and stay quiet in a log.

On a TTY a bar is drawn as usual (tqdm). Off a TTY (CI, a pipe, a file) no bar is drawn, so a
log holds whole lines only: progress that matters there is logged per finished item by the
caller (``logging``).
"""

from __future__ import annotations

import sys
from typing import Any

from tqdm.auto import tqdm


def interactive() -> bool:
    """True when standard error is a terminal (bars are drawn)."""
    stream = sys.stderr
    return bool(getattr(stream, "isatty", None)) and stream.isatty()


def progress_bar(iterable: Any = None, *, disable: bool = False, **kwargs: Any) -> tqdm:
    """A tqdm bar over ``iterable``, disabled when asked or when stderr is not a terminal."""
    return tqdm(iterable, disable=disable or not interactive(), **kwargs)
