"""Paths stored inside an artefact are relative to it, so a workdir or run folder can be moved.

`stored_path` writes a path as seen from the folder that stores it; `resolved_path` reads one
back. Absolute paths (written by older versions, or pointing at something that does not move
with the folder) are read as they are.
"""

from __future__ import annotations

import os
from pathlib import Path

from orchardnav.errors import OrchardNavError
from orchardnav.keys import BUILTIN_PREFIX


def stored_path(path: str | Path, base: str | Path) -> str:
    """``path`` relative to the folder ``base`` (``..`` where it lies outside), POSIX-style; a
    built-in controller's name (`keys.BUILTIN_PREFIX`) as it is."""
    if str(path).startswith(BUILTIN_PREFIX):
        return str(path)
    rel = os.path.relpath(Path(path).resolve(), Path(base).resolve())
    return Path(rel).as_posix()


def resolved_path(stored: str | Path, base: str | Path) -> Path:
    """The path ``stored`` in folder ``base`` (by `stored_path`, or absolute), made absolute; a
    built-in controller's name as it is."""
    if str(stored).startswith(BUILTIN_PREFIX):
        return Path(str(stored))
    p = Path(stored)
    return p if p.is_absolute() else Path(os.path.normpath(Path(base).resolve() / p))


def make_folder(folder: str | Path, what: str, flag: str) -> list[Path]:
    """Create the output folder ``folder`` (a ``what``, given by ``flag``) with its parents.

    Returns the folders this call created, outermost first, so a refused run can remove them.
    A file in its place, or a folder that cannot be made, is one `OrchardNavError` line.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OrchardNavError(f"{folder}: is a file, not a folder; pick another {flag}")
    missing, up = [], folder
    while not up.exists() and up != up.parent:
        missing.append(up)
        up = up.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OrchardNavError(f"{folder}: cannot make this {what} ({exc.strerror})") from None
    return missing[::-1]
