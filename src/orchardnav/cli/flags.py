"""Command-line options generated from config dataclasses: a flag and a config key never disagree.

Every scalar field (bool, int, float, str, a union of them, or one of them or None; a union's
flag takes its first type) of a frozen dataclass, and of its nested dataclass fields, becomes a
``--flag`` whose help is the field's one-line docstring. Nested sections are prefixed
(``augment.flip_p`` → ``--augment-flip-p``) unless listed in ``unprefixed``
(``trainer.batch_size`` → ``--batch-size``). Tuples and the like are set with a YAML
``--config`` file, which flags then override. `add_flags` gives a typer command one option
per flag; `build_config` turns the given values back into a config.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
import typing
from pathlib import Path
from typing import Any

import typer

from orchardnav.config import load_yaml
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import BACKENDS, RAY_EXTRA, Backend, as_backend

SCALARS = (bool, int, float, str)


def field_docs(cls: type) -> dict[str, str]:
    """The one-line docstring under each field of a dataclass (and its bases), by field name."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):  # a subclass's docstring wins over its base's
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:], strict=False):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


@dataclasses.dataclass(frozen=True)
class Flag:
    """One generated option."""

    param: str
    """Python parameter name."""
    path: tuple[str, ...]
    """Where it goes in the config, e.g. ("trainer", "batch_size")."""
    type: type
    """bool, int, float or str."""
    help: str
    """From the field's docstring."""


@dataclasses.dataclass(frozen=True)
class FlagStyle:
    """How a config's fields are named as flags."""

    unprefixed: tuple[str, ...] = ()
    """Nested sections whose fields are flags without the section's prefix."""
    hidden: frozenset[tuple[str, ...]] = frozenset()
    """Field paths that get no flag."""
    only: tuple[str, ...] | None = None
    """Top-level fields to expose (None: all)."""
    rename: tuple[tuple[str, str], ...] = ()
    """(field name, flag parameter name) pairs for fields whose flag reads better another way."""


def flags_of(cls: type, style: FlagStyle = FlagStyle(), prefix: tuple[str, ...] = ()) -> list[Flag]:
    """Flags for the scalar fields of ``cls`` and of its nested dataclass fields."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    out: list[Flag] = []
    for f in dataclasses.fields(cls):
        if not prefix and style.only is not None and f.name not in style.only:
            continue
        tp = hints[f.name]
        path = (*prefix, f.name)
        if path in style.hidden:
            continue
        if dataclasses.is_dataclass(tp):
            out += flags_of(tp, style, path)  # type: ignore[arg-type]
            continue
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if tp not in SCALARS and not (args and all(a in SCALARS for a in args)):
            continue  # tuples and the like: --config; a union of scalars is its first
        base = tp if tp in SCALARS else args[0]
        shown = [p for p in path[:-1] if p not in style.unprefixed] + [dict(style.rename).get(f.name, f.name)]
        out.append(Flag("_".join(shown), path, base, docs.get(f.name, "")))
    names = [fl.param for fl in out]
    dupes = {n for n in names if names.count(n) > 1}
    if dupes:
        raise RuntimeError(f"{cls.__name__}: generated flags collide: {sorted(dupes)}")
    return out


def option(flag: Flag) -> inspect.Parameter:
    """The typer option of ``flag`` (default None: not given, the config's value stands)."""
    name = "--" + flag.param.replace("_", "-")
    decl = f"{name}/--no-{name[2:]}" if flag.type is bool else name
    return inspect.Parameter(
        flag.param, inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(None, decl, help=flag.help, show_default=False),
        annotation=flag.type | None,
    )


def build_config(
    cls: type, config_file: Path | None, values: dict[str, Any], base: Any = None,
    style: FlagStyle = FlagStyle(),
) -> Any:
    """``base`` (or ``config_file``, or the defaults), then every flag that was given."""
    cfg = base
    if cfg is None:
        cfg = load_yaml(cls, config_file) if config_file is not None else cls()
    for flag in flags_of(cls, style):
        value = values.get(flag.param)
        if value is not None:
            cfg = replace_path(cfg, flag.path, value)
    return cfg


def replace_path(obj: Any, path: tuple[str, ...], value: Any) -> Any:
    """``obj`` with the (nested) field at ``path`` set to ``value``; a bad value is one error line."""
    if len(path) > 1:
        value = replace_path(getattr(obj, path[0]), path[1:], value)
    try:
        return dataclasses.replace(obj, **{path[0]: value})
    except (ValueError, OrchardNavError) as exc:
        raise OrchardNavError(f"--{path[-1].replace('_', '-')}: {exc}") from exc


def param(name: str, tp: Any, default: Any) -> inspect.Parameter:
    """A keyword-only parameter of a generated command."""
    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=tp)


def command_with_flags(
    cls: type, fixed: list[inspect.Parameter], run: Any, doc: str, style: FlagStyle = FlagStyle(),
) -> Any:
    """A typer command taking ``fixed`` parameters, then one option per flag of ``cls``.

    ``run(kwargs, flag_values)`` is called with the fixed parameters' values and the flags'
    (None where not given); `build_config` turns the latter into a config.
    """

    def call(kwargs: dict[str, Any], values: dict[str, dict[str, Any]]) -> None:
        run(kwargs, values["config"])

    return command_with_configs({"config": (cls, style)}, fixed, call, doc)


def command_with_configs(
    configs: dict[str, tuple[type, FlagStyle]], fixed: list[inspect.Parameter], run: Any, doc: str,
) -> Any:
    """A typer command taking ``fixed`` parameters, then the flags of each config class.

    ``run(kwargs, values)`` is called with the fixed parameters' values and, for each key of
    ``configs``, that config's flag values (None where not given).
    """
    flags = {key: flags_of(cls, style) for key, (cls, style) in configs.items()}
    seen = [p.name for p in fixed] + [f.param for fl in flags.values() for f in fl]
    dupes = sorted({n for n in seen if seen.count(n) > 1})
    if dupes:
        raise RuntimeError(f"generated flags collide: {dupes}")

    def command(**kwargs: Any) -> None:
        values = {key: {f.param: kwargs.pop(f.param) for f in fl} for key, fl in flags.items()}
        run(kwargs, values)

    params = fixed + [option(f) for fl in flags.values() for f in fl]
    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__doc__ = doc
    return command


# -- values of a few plain options ------------------------------------------------------------------


FRAME_SIDES = (8, 4096)
"""The camera frame sides a graph is exported or timed for, px: up to a 4K camera's."""


def frame_size(text: str, flag: str = "--frame-size") -> tuple[int, int]:
    """``"480x640"`` → (480, 640): a frame's height and width, px, each within `FRAME_SIDES`."""
    try:
        h, w = (int(v) for v in text.lower().replace("×", "x").split("x"))
    except ValueError:
        raise OrchardNavError(f"{flag} must be HEIGHTxWIDTH in px, e.g. 480x640; got {text!r}") from None
    low, high = FRAME_SIDES
    if not (low <= h <= high and low <= w <= high):
        raise OrchardNavError(f"{flag} {text}: each side must be {low} to {high} px, e.g. 480x640")
    return h, w


def named_paths(items: list[str], flag: str) -> dict[str, Path]:
    """``["vae=runs/p", …]`` → {"vae": Path("runs/p"), …}; each path must exist."""
    out: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise OrchardNavError(f"{flag} takes NAME=PATH, got {item!r}")
        if not Path(path).exists():
            raise OrchardNavError(f"{flag} {name}: {path} does not exist")
        out[name] = Path(path)
    return out


# -- where a command's flights are flown ------------------------------------------------------------

WORKERS_HELP = ("Roll-out processes, or Ray actors with --backend ray (default: the number of cores; "
                "on a Ray cluster named by --address, its CPUs).")
_RAY_EXTRA_HELP = RAY_EXTRA.replace("[", "\\[")  # Rich's help markup would read [scale] as a style
BACKEND = param("backend", str, typer.Option(
    "local", help=f"Where flights are flown: {' or '.join(BACKENDS)} (actors on a Ray cluster, the "
                  f"files sent back here; {_RAY_EXTRA_HELP})."))
ADDRESS = param("address", str | None, typer.Option(
    None, help="The Ray cluster to fly on with --backend ray: ray://HEAD:10001, HEAD:6379 or auto; "
               "default: start a local Ray instance with --workers CPUs."))


RUNTIME = param("runtime", str, typer.Option(
    "auto", help="What the controller flies on: auto (its exported graph on onnxruntime where that is "
                 "installed, else torch), torch or onnxruntime; ross2013 flies in numpy whatever this says."))


def chosen_backend(kind: str, workers: int | None, address: str | None) -> Backend:
    """The `Backend` that ``--backend``, ``--workers`` and ``--address`` name, checked before
    anything is flown: a bad choice, or Ray asked for and not installed, is one error line."""
    return as_backend(Backend(kind, workers, address))


def ints(text: str, what: str) -> list[int]:
    """Comma-separated integers, or one clear error naming ``what``."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise OrchardNavError(f"{what}: expected comma-separated integers, got {text!r}") from None
    if not values:
        raise OrchardNavError(f"{what}: name at least one, got {text!r}")
    return values
