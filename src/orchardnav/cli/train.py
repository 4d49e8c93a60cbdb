"""`orchardnav train …`: fit the VAE, the latent policy and the baselines.

The options are generated from the config dataclasses (`VAETrainConfig`, `PolicyTrainConfig`),
help text from their field docstrings, so a flag and a config key never disagree: every scalar
field is a flag (``trainer.batch_size`` → ``--batch-size``, ``model.image_size`` →
``--image-size``, ``augment.flip_p`` → ``--augment-flip-p``); tuples (layer sizes) are set with
``--config FILE.yaml``, which flags then override.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import textwrap
import typing
from pathlib import Path
from typing import Any

import typer

from orchardnav.config import load_yaml

app = typer.Typer(help="Fit the VAE, the latent policy and the baselines.", no_args_is_help=True)

SCALARS = (bool, int, float, str)
UNPREFIXED = ("trainer", "model")
"""Nested sections whose fields are flags without a prefix."""
HIDDEN = {("model", "latent_dim"), ("model", "state_dim")}
"""Fields with no flag: the policy takes its latent size from the VAE and the state is fixed."""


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


def flags_of(cls: type, prefix: tuple[str, ...] = ()) -> list[Flag]:
    """Flags for the scalar fields of ``cls`` and of its nested dataclass fields."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    out: list[Flag] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out += flags_of(tp, (*prefix, f.name))
            continue
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if tp not in SCALARS and not (len(args) == 1 and args[0] in SCALARS):
            continue  # tuples and the like: --config
        base = tp if tp in SCALARS else args[0]
        path = (*prefix, f.name)
        if cls.__name__ == "PolicyConfig" and path[-2:] in HIDDEN:
            continue
        shown = [p for p in path[:-1] if p not in UNPREFIXED] + [path[-1]]
        out.append(Flag("_".join(shown), path, base, docs.get(f.name, "")))
    names = [fl.param for fl in out]
    dupes = {n for n in names if names.count(n) > 1}
    if dupes:
        raise RuntimeError(f"{cls.__name__}: generated flags collide: {sorted(dupes)}")
    return out


def _option(flag: Flag) -> inspect.Parameter:
    name = "--" + flag.param.replace("_", "-")
    decl = f"{name}/--no-{name[2:]}" if flag.type is bool else name
    return inspect.Parameter(
        flag.param, inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(None, decl, help=flag.help, show_default=False),
        annotation=flag.type | None,
    )


def build_config(
    cls: type, config_file: Path | None, values: dict[str, Any], base: Any = None
) -> Any:
    """``base`` (or ``config_file``, or the defaults), then every flag that was given."""
    cfg = base
    if cfg is None:
        cfg = load_yaml(cls, config_file) if config_file is not None else cls()
    for flag in flags_of(cls):
        value = values.get(flag.param)
        if value is not None:
            cfg = _replace(cfg, flag.path, value)
    return cfg


def _saved_config(cls: type, run_dir: Path) -> Any:
    """The training config a run was started with (what --resume continues), if any."""
    from orchardnav.config import from_dict
    from orchardnav.models.checkpoint import CONFIG_FILE, read_run_config

    if not (run_dir / CONFIG_FILE).is_file():
        return None
    return from_dict(cls, read_run_config(run_dir).train)


def _replace(obj: Any, path: tuple[str, ...], value: Any) -> Any:
    from orchardnav.errors import OrchardNavError

    if len(path) > 1:
        value = _replace(getattr(obj, path[0]), path[1:], value)
    try:
        return dataclasses.replace(obj, **{path[0]: value})
    except ValueError as exc:
        raise OrchardNavError(f"--{path[-1].replace('_', '-')}: {exc}") from exc


def _command(cls: type, fixed: list[inspect.Parameter], run: Any, doc: str) -> Any:
    """A typer command with ``fixed`` parameters, then one option per config flag."""
    flags = flags_of(cls)

    def command(**kwargs: Any) -> None:
        config_file = kwargs.pop("config")
        base = None
        if kwargs["resume"] and config_file is None:
            base = _saved_config(cls, kwargs["out"])
        cfg = build_config(cls, config_file, kwargs, base)
        run(cfg, kwargs)

    params = fixed + [_option(f) for f in flags]
    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__doc__ = doc
    return command


def _p(name: str, tp: Any, default: Any) -> inspect.Parameter:
    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=tp)


_DATA = _p("data", Path, typer.Option(..., "--data", help="Flight dataset folder."))
_OUT = _p("out", Path, typer.Option(..., "--out", help="Run folder to write."))
_RESUME = _p("resume", bool, typer.Option(
    False, "--resume", help="Continue the killed run in --out where it stopped."))
_CONFIG = _p("config", Path | None, typer.Option(
    None, "--config", help="YAML training config (a run's config.yaml 'train' section shape)."))
_EPISODES = _p("episodes", str | None, typer.Option(
    None, "--episodes", help="Comma-separated episode ids to use (default all)."))


def _episodes(text: str | None) -> list[int] | None:
    from orchardnav.errors import OrchardNavError

    if not text:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise OrchardNavError(f"--episodes: expected ids like 0,3,4, got {text!r}") from exc


def _run_vae(cfg: Any, kw: dict[str, Any]) -> None:
    from orchardnav.train.vae import train_vae

    out = train_vae(kw["data"], kw["out"], cfg, episodes=_episodes(kw["episodes"]),
                    resume=kw["resume"])
    typer.echo(f"VAE run: {out}")


def _run_policy(cfg: Any, kw: dict[str, Any]) -> None:
    from orchardnav.train.policy import train_policy

    out = train_policy(kw["vae"], kw["data"], kw["out"], cfg, max_iteration=kw["max_iteration"],
                       episodes=_episodes(kw["episodes"]), resume=kw["resume"])
    typer.echo(f"policy run: {out}  (load with orchardnav.train.load_controller)")


def _run_baseline(name: str, cfg: Any, kw: dict[str, Any]) -> None:
    from orchardnav.train.baselines import train_baseline

    out = train_baseline(name, kw["data"], kw["out"], cfg, max_iteration=kw["max_iteration"],
                         episodes=_episodes(kw["episodes"]), resume=kw["resume"])
    typer.echo(f"{name} run: {out}  (load with orchardnav.train.load_controller)")


def _register() -> None:
    from orchardnav.train.baselines import BASELINE_HELP, BASELINES, config_type
    from orchardnav.train.policy import PolicyTrainConfig
    from orchardnav.train.vae import VAETrainConfig

    app.command("vae")(_command(
        VAETrainConfig, [_DATA, _OUT, _RESUME, _CONFIG, _EPISODES], _run_vae,
        "Fit the VAE on every frame of --data (paper defaults: β = 3, Adam 5e-5, batch 128).",
    ))
    vae = _p("vae", Path, typer.Option(..., "--vae", help="A `train vae` run folder."))
    max_it = _p("max_iteration", int | None, typer.Option(
        None, "--max-iteration", help="Use demonstrations of iterations ≤ this (default all)."))
    app.command("policy")(_command(
        PolicyTrainConfig, [vae, _DATA, _OUT, max_it, _RESUME, _CONFIG, _EPISODES], _run_policy,
        "Fit the latent policy on the pilot's demonstrations through the frozen VAE encoder.",
    ))
    baseline = typer.Typer(help="Fit a baseline controller (paper, Sec. 4.2).",
                           no_args_is_help=True)
    data = _p("data", Path | None, typer.Option(
        None, "--data", help="Flight dataset folder (not needed to convert dronet-pretrained)."))
    for name in BASELINES:
        baseline.command(name)(_command(
            config_type(name), [data, _OUT, max_it, _RESUME, _CONFIG, _EPISODES],
            functools.partial(_run_baseline, name), BASELINE_HELP[name],
        ))
    app.add_typer(baseline, name="baseline")


_register()
