"""Paths stored inside an artefact are relative to it, so a workdir or run folder can be moved.

`stored_path` writes a path as seen from the folder that stores it; `resolved_path` reads one
back. Absolute paths (written by older versions, or pointing at something that does not move
with the folder) are read as they are.
"""

from __future__ import annotations

import os
from pathlib import Path


def stored_path(path: str | Path, base: str | Path) -> str:
    """``path`` relative to the folder ``base`` (``..`` where it lies outside), POSIX-style."""
    rel = os.path.relpath(Path(path).resolve(), Path(base).resolve())
    return Path(rel).as_posix()


def resolved_path(stored: str | Path, base: str | Path) -> Path:
    """The path ``stored`` in folder ``base`` (by `stored_path`, or absolute), made absolute."""
    p = Path(stored)
    return p if p.is_absolute() else Path(os.path.normpath(Path(base).resolve() / p))
