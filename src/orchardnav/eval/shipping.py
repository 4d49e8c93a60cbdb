"""Files sent between this process and a worker that shares no file system with it (a Ray actor
on another machine): a folder as plain data, and a controller as the files `load_controller` reads.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import CONFIG_FILE, WEIGHTS_FILE
from orchardnav.models.onnx_runtime import is_onnx_file

FolderFiles = dict[str, bytes]
"""Files by their POSIX path relative to a folder → contents."""


@dataclass(frozen=True)
class FolderCopy:
    """A folder's tree as plain data: its sub-folders (empty ones too) and its files."""

    folders: tuple[str, ...]
    """Sub-folders, POSIX paths relative to the folder, parents first."""
    files: FolderFiles
    """Every file under it."""


RUN_FILES = (CONFIG_FILE, WEIGHTS_FILE)
"""What `models.registry.load_controller` reads from a run folder."""


def read_folder(folder: Path) -> FolderCopy:
    """The tree under ``folder``: its sub-folders and every file's contents."""
    folder = Path(folder)
    paths = sorted(folder.rglob("*"))
    return FolderCopy(tuple(p.relative_to(folder).as_posix() for p in paths if p.is_dir()),
                      {p.relative_to(folder).as_posix(): p.read_bytes() for p in paths if p.is_file()})


def write_folder(copy: FolderCopy, folder: Path) -> None:
    """Write ``copy`` as the folder ``folder`` (replacing one that is there), all at once: it is
    filled aside and renamed, so a kill leaves either the old folder or the whole new one."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(f".{folder.name}.tmp")
    inside = tmp.resolve()
    for rel in (*copy.folders, *copy.files):
        if not (tmp / rel).resolve().is_relative_to(inside):
            raise OrchardNavError(f"{folder}: refusing a path outside it ({rel!r})")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    for rel in copy.folders:
        (tmp / rel).mkdir(parents=True, exist_ok=True)
    for rel, data in copy.files.items():
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_bytes(data)
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)


@dataclass(frozen=True)
class ShippedController:
    """A controller's files, to load it where its run folder is not."""

    source: str
    """Its run folder (or ``.onnx`` file) on the sending machine, resolved."""
    stamp: int
    """Modification time of its weights there, ns: a refitted controller is a new one."""
    files: FolderFiles
    """``config.yaml`` and ``model.safetensors`` of a run folder, or the one ``.onnx`` file."""


def weights_of(path: Path) -> Path:
    """The file that holds a controller's weights: the ``.onnx`` file, or the run's safetensors."""
    return path if is_onnx_file(path) else path / WEIGHTS_FILE


def ship_controller(run: str | Path) -> ShippedController:
    """The files of the controller at ``run`` (a run folder, or an exported ``.onnx`` file)."""
    path = Path(run).resolve()
    weights = weights_of(path)
    if not weights.is_file():
        raise OrchardNavError(f"{run}: no controller here ({weights.name} not found)")
    names = [path] if is_onnx_file(path) else [path / n for n in RUN_FILES]
    missing = [p.name for p in names if not p.is_file()]
    if missing:
        raise OrchardNavError(f"{run}: not a controller's run folder ({', '.join(missing)} missing)")
    return ShippedController(str(path), os.stat(weights).st_mtime_ns, {p.name: p.read_bytes() for p in names})


@contextlib.contextmanager
def unpacked(shipped: ShippedController) -> Iterator[Path]:
    """The controller's files in a temporary folder, as `load_controller` takes them: the run
    folder, or the ``.onnx`` file in it. Removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="orchardnav-controller-") as tmp:
        for name, data in shipped.files.items():
            (Path(tmp) / name).write_bytes(data)
        source = Path(shipped.source)
        yield Path(tmp) / source.name if is_onnx_file(source) else Path(tmp)
