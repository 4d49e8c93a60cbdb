"""Frozen-dataclass configs saved to and loaded from YAML next to the artefacts they made."""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from orchardnav.errors import OrchardNavError

T = TypeVar("T")



INSTRUMENT_VERSION = 2
"""Version of the measuring instrument: the simulated pilot's rules and steering and the orchard
generator, which decide every intervention rate and distance. Saved in every loop's profile; a
workdir made with another version is refused, not mixed (2: the pilot looks ahead along the
drone's path, steers a damped line, never turns the drone across the lane to dodge a tree and
slows it near trees; lanes a centred drone can pass; the paper's row lengths)."""


def to_dict(obj: Any) -> Any:
    """A dataclass (nested ones too) as plain YAML/JSON-safe data."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj


_SCALAR_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _bad(path: str, expected: str, value: Any) -> OrchardNavError:
    return OrchardNavError(f"{path}: expected {expected}, got {value!r}")


def _build(tp: Any, value: Any, path: str) -> Any:
    """``value`` as type ``tp``; a scalar of the wrong type is an error naming ``path``."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):  # type: ignore[arg-type]
            return value
        return from_dict(tp, value, path)  # type: ignore[arg-type]
    if origin in (types.UnionType, typing.Union):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _build(args[0], value, path) if len(args) == 1 else value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise _bad(path, "a list", value)
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise _bad(path, f"a list of {len(args)}", value)
        return tuple(_build(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if tp in _SCALAR_NAMES:
        # bool is an int in Python, but `epochs: true` is a mistake, not 1
        ok = isinstance(value, tp) and (tp is bool or not isinstance(value, bool))
        if tp is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if not ok:
            raise _bad(path, _SCALAR_NAMES[tp], value)
    return value


def from_dict(cls: type[T], data: dict[str, Any], path: str = "") -> T:
    """Build dataclass ``cls`` from plain data.

    Unknown keys and a scalar of the wrong type (a string where a number belongs) are errors
    naming the field by its dotted path (``trainer.epochs``) and the bad value.

    Args:
        cls: the dataclass.
        data: its fields as plain data (YAML, JSON).
        path: where ``data`` sits in an enclosing config, for the messages ("" at the top).
    """
    where = path or cls.__name__
    if not isinstance(data, dict):
        raise OrchardNavError(f"{where}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(data) - names
    if unknown:
        raise OrchardNavError(
            f"{where}: unknown keys {sorted(unknown)}; expected some of {sorted(names)}"
        )
    prefix = f"{path}." if path else ""
    kwargs = {k: _build(hints[k], v, prefix + k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise OrchardNavError(f"{where}: {exc}") from exc


def save_yaml(obj: Any, path: str | Path) -> None:
    """Write a dataclass (or plain data) as YAML, atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(to_dict(obj), sort_keys=False))
    tmp.replace(path)


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Read a dataclass of type ``cls`` from a YAML file."""
    path = Path(path)
    if not path.is_file():
        what = "is a directory, not a config file" if path.is_dir() else "config file not found"
        raise OrchardNavError(f"{path}: {what}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise OrchardNavError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from exc
    try:
        return from_dict(cls, data or {})
    except OrchardNavError as exc:
        raise OrchardNavError(f"{path}: {exc}") from exc
