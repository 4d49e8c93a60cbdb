"""`orchardnav train …`: fit the VAE, the latent policy and the baselines.

The options are generated from the config dataclasses (`VAETrainConfig`, `PolicyTrainConfig`,
each baseline's `orchardnav.train.config_type`), help text from their field docstrings, so a
flag and a config key never disagree: every scalar field is a flag (``trainer.batch_size`` →
``--batch-size``, ``model.image_size`` → ``--image-size``, ``augment.flip_p`` →
``--augment-flip-p``); tuples (layer sizes) are set with ``--config FILE.yaml``, which flags
then override. The baselines' sub-commands and their help come from the model registry's
table (`orchardnav.models.registry.BASELINES`).

``train vae`` and ``train baseline dronet`` also run under torchrun, data-parallel
(``torchrun --nproc-per-node N -m orchardnav train vae …``; ``--batch-size`` is per rank); rank 0
alone logs progress and prints the result.
"""

from __future__ import annotations

import functools
import inspect
import logging
from pathlib import Path
from typing import Any

import typer

from orchardnav.cli.flags import FlagStyle, build_config, command_with_flags, param
from orchardnav.models.registry import BASELINES, controller_help
from orchardnav.train import (
    PolicyTrainConfig,
    VAETrainConfig,
    config_type,
    train_baseline,
    train_policy,
    train_vae,
)
from orchardnav.train.distributed import is_main_process, refuse_torchrun

app = typer.Typer(help="Fit the VAE, the latent policy and the baselines.", no_args_is_help=True)

TRAIN_STYLE = FlagStyle(unprefixed=("trainer", "model"))
"""Trainer and model fields are flags without a prefix."""
POLICY_STYLE = FlagStyle(unprefixed=("trainer", "model"),
                         hidden=frozenset({("model", "latent_dim"), ("model", "state_dim")}))
"""The policy takes its latent size from the VAE and the state is fixed: those get no flag."""


def style_of(cls: type) -> FlagStyle:
    """How the fields of training config ``cls`` become flags."""
    return POLICY_STYLE if cls.__name__ == "PolicyTrainConfig" else TRAIN_STYLE


def _saved_config(cls: type, run_dir: Path) -> Any:
    """The training config a run was started with (what --resume continues), if any."""
    from orchardnav.config import from_dict
    from orchardnav.models.checkpoint import CONFIG_FILE, read_run_config

    if not (run_dir / CONFIG_FILE).is_file():
        return None
    return from_dict(cls, read_run_config(run_dir).train)


def _command(cls: type, fixed: list[inspect.Parameter], run: Any, doc: str) -> Any:
    """A typer command with ``fixed`` parameters, then one option per config flag."""

    def call(kwargs: dict[str, Any], values: dict[str, Any]) -> None:
        if not is_main_process():  # one torchrun rank of several: rank 0 tells the story
            logging.getLogger("orchardnav").setLevel(logging.WARNING)
        config_file = kwargs.pop("config")
        base = None
        if kwargs["resume"] and config_file is None:
            base = _saved_config(cls, kwargs["out"])
        run(build_config(cls, config_file, values, base, style_of(cls)), kwargs)

    return command_with_flags(cls, fixed, call, doc, style_of(cls))


_p = param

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


def _echo(text: str) -> None:
    """Print on rank 0 only (every process when there is no torchrun)."""
    if is_main_process():
        typer.echo(text)


def _run_vae(cfg: Any, kw: dict[str, Any]) -> None:
    out = train_vae(kw["data"], kw["out"], cfg, episodes=_episodes(kw["episodes"]),
                    resume=kw["resume"])
    _echo(f"VAE run: {out}")


def _run_policy(cfg: Any, kw: dict[str, Any]) -> None:
    refuse_torchrun("train policy")
    out = train_policy(kw["vae"], kw["data"], kw["out"], cfg, max_iteration=kw["max_iteration"],
                       episodes=_episodes(kw["episodes"]), resume=kw["resume"])
    typer.echo(f"policy run: {out}  (load with orchardnav.train.load_controller)")


def _run_baseline(name: str, cfg: Any, kw: dict[str, Any]) -> None:
    out = train_baseline(name, kw["data"], kw["out"], cfg, max_iteration=kw["max_iteration"],
                         episodes=_episodes(kw["episodes"]), resume=kw["resume"])
    _echo(f"{name} run: {out}  (load with orchardnav.train.load_controller)")


def _register() -> None:
    app.command("vae")(_command(
        VAETrainConfig, [_DATA, _OUT, _RESUME, _CONFIG, _EPISODES], _run_vae,
        "Fit the VAE on every frame of --data (paper defaults: β = 3, Adam 5e-5, batch 128). "
        "Data-parallel under torchrun: torchrun --nproc-per-node N -m orchardnav train vae …, "
        "--batch-size per rank.",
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
            functools.partial(_run_baseline, name), controller_help(name),
        ))
    app.add_typer(baseline, name="baseline")


_register()
