"""The one table of model names: each name → its config class, factory and controller loader.

`MODELS` is static data. Each entry names its parts by entry point, ``"module:attribute"``
(as Gymnasium's ``entry_point="pkg.mod:Class"``), and only a lookup (`get_model`) imports
them, so listing the names, the controllers or their descriptions imports no model module,
and no model module registers itself.

Kinds:

* ``controller``: the paper's controller, flown by the imitation loop (``vae_controller``, the
  loop's ``vae``);
* ``baseline``: a controller the paper compares it with (``ross2013``, ``dronet``,
  ``dronet-pretrained``), trained by ``orchardnav train baseline NAME``;
* ``component``: a part of a controller that does not fly alone (``vae``, ``latent_policy``),
  or that watches one fly (``risk_monitor``, ``row_end_detector``).

Checkpoints store the model name (`orchardnav.models.checkpoint`), so `load_model` rebuilds a
run from its folder and refuses a run of another architecture by name.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

from orchardnav.config import from_dict
from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import WEIGHTS_FILE, RunConfig, load_weights, read_run_config

Kind = Literal["controller", "baseline", "component"]
KINDS: tuple[str, ...] = get_args(Kind)
"""What an entry is (the module docstring says each)."""


@dataclass(frozen=True)
class ModelEntry:
    """One row of the table: names only, nothing imported."""

    name: str
    """Model name, also written into checkpoints."""
    config: str
    """Entry point of the config class, a frozen dataclass of the model's sizes."""
    factory: str
    """Entry point of ``factory(config) -> model`` (an ``nn.Module``)."""
    kind: Kind
    """``controller``, ``baseline`` or ``component``."""
    description: str
    """One line for listings and the CLI's help."""
    load_controller: str = ""
    """Entry point of ``load_controller(run_dir, device=...) -> Controller``; empty for a
    model that does not fly alone."""
    controller: str = ""
    """Name the imitation loop trains and flies it by (`CONTROLLERS`); empty if it does not."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind must be one of {KINDS}, got {self.kind!r}")
        flies = self.kind != "component"
        if flies != bool(self.load_controller) or flies != bool(self.controller):
            raise ValueError(
                f"{self.name}: a {self.kind} needs a controller loader and a controller name "
                f"exactly when it flies (got {self.load_controller!r}, {self.controller!r})"
            )


_M = "orchardnav.models"

MODELS: tuple[ModelEntry, ...] = (
    ModelEntry(
        "vae", f"{_M}.vae:VAEConfig", f"{_M}.vae:VAE", "component",
        "β-VAE image encoder/decoder (paper, Sec. 3.2.1).",
    ),
    ModelEntry(
        "latent_policy", f"{_M}.policy:PolicyConfig", f"{_M}.policy:LatentPolicy", "component",
        "MLP on the VAE latent + the drone state (paper, Sec. 3.2.2).",
    ),
    ModelEntry(
        "risk_monitor", f"{_M}.monitor:MonitorConfig", f"{_M}.monitor:RiskMonitor", "component",
        "A VAE controller's risk score per tick (reconstruction, latent distance, ensemble "
        "spread), alarming before the pilot takes over.",
    ),
    ModelEntry(
        "row_end_detector", f"{_M}.row_end:RowEndConfig", f"{_M}.row_end:RowEndDetector", "component",
        "Frozen VAE encoder + MLP head: the probability that the row ends within a few metres.",
    ),
    ModelEntry(
        "vae_controller", f"{_M}.vae_controller:VAEControllerConfig",
        f"{_M}.vae_controller:VAEController", "controller",
        "The paper's controller: VAE encoder (μ) + latent policy.",
        load_controller=f"{_M}.vae_controller:load_vae_controller", controller="vae",
    ),
    ModelEntry(
        "ross2013", f"{_M}.ross2013:Ross2013Config", f"{_M}.ross2013:Ross2013Model", "baseline",
        "baseline1: Ross et al. 2013 visual features + ridge regression (α by cross-validation).",
        load_controller=f"{_M}.ross2013:load_ross2013_controller", controller="ross2013",
    ),
    ModelEntry(
        "dronet", f"{_M}.dronet:DroNetConfig", f"{_M}.dronet:DroNet", "baseline",
        "baseline2: DroNet ResNet-8 retrained on 128×128 RGB (tanh yaw-rate output), "
        "trained like the latent policy.",
        load_controller=f"{_M}.dronet:load_dronet_controller", controller="dronet",
    ),
    ModelEntry(
        "dronet-pretrained", f"{_M}.dronet:PretrainedDroNetConfig", f"{_M}.dronet:DroNet",
        "baseline",
        "baseline2 (pre-trained): DroNet's Keras weights (200×200 grayscale, --weights), "
        "converted, optionally fine-tuned (--finetune).",
        load_controller=f"{_M}.dronet:load_dronet_controller", controller="dronet-pretrained",
    ),
)
"""Every model name, in listing order."""

_BY_NAME: dict[str, ModelEntry] = {e.name: e for e in MODELS}
_BY_CONTROLLER: dict[str, ModelEntry] = {e.controller: e for e in MODELS if e.controller}

CONTROLLERS: tuple[str, ...] = tuple(_BY_CONTROLLER)
"""Controllers the imitation loop trains and flies: ``vae`` (the paper's), then the baselines."""
BASELINES: tuple[str, ...] = tuple(e.controller for e in MODELS if e.kind == "baseline")
"""Controllers ``orchardnav train baseline NAME`` fits (their model names too)."""


@dataclass(frozen=True)
class ModelSpec:
    """One table entry with its entry points imported."""

    name: str
    """Model name, also written into checkpoints."""
    config_cls: type
    """Frozen dataclass holding the model's sizes."""
    factory: Callable[[Any], Any]
    """``factory(config) -> model`` (an ``nn.Module`` for torch models)."""
    load_controller: Callable[..., Any] | None = None
    """``load_controller(run_dir, device=...) -> Controller`` for runs whose model flies."""
    description: str = ""
    """One line for listings."""
    kind: str = "component"
    """``controller``, ``baseline`` or ``component``."""


def resolve(entry_point: str) -> Any:
    """The object an entry point ``"package.module:attribute"`` names (imports the module)."""
    module, sep, attr = entry_point.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"entry point must be 'module:attribute', got {entry_point!r}")
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def available_models() -> list[str]:
    """Model names, sorted."""
    return sorted(_BY_NAME)


def model_entry(name: str) -> ModelEntry:
    """The table row of model ``name``; an unknown name is an error listing the known ones."""
    if name not in _BY_NAME:
        raise OrchardNavError(f"unknown model {name!r}; registered: {sorted(_BY_NAME)}")
    return _BY_NAME[name]


@functools.cache
def get_model(name: str) -> ModelSpec:
    """The spec of model ``name``, its entry points imported; unknown names list the known."""
    entry = model_entry(name)
    return ModelSpec(
        name=entry.name,
        config_cls=resolve(entry.config),
        factory=resolve(entry.factory),
        load_controller=resolve(entry.load_controller) if entry.load_controller else None,
        description=entry.description,
        kind=entry.kind,
    )


def controller_entry(name: str) -> ModelEntry:
    """The table row of controller ``name`` (one of `CONTROLLERS`): ``vae`` → ``vae_controller``."""
    if name not in _BY_CONTROLLER:
        raise OrchardNavError(f"unknown controller {name!r}; expected one of {list(CONTROLLERS)}")
    return _BY_CONTROLLER[name]


def controller_help(name: str) -> str:
    """The one-line description of controller ``name`` (one of `CONTROLLERS`)."""
    return controller_entry(name).description


def make_model(name: str, config: Any = None) -> Any:
    """Build model ``name`` from ``config`` (its config class's defaults when None)."""
    spec = get_model(name)
    if config is None:
        config = spec.config_cls()
    if not isinstance(config, spec.config_cls):
        raise TypeError(
            f"model {name!r} takes a {spec.config_cls.__name__}, got {type(config).__name__}"
        )
    return spec.factory(config)


def build_model(cfg: RunConfig) -> Any:
    """A fresh model of the run's architecture and sizes (weights not loaded)."""
    spec = get_model(cfg.model)
    return spec.factory(from_dict(spec.config_cls, cfg.model_config))


def load_model(run_dir: str | Path, model: str | None = None, device: str = "cpu") -> Any:
    """The run's best weights in a module of its architecture, in eval mode on ``device``.

    Args:
        run_dir: a run folder (``config.yaml`` + ``model.safetensors``).
        model: the model name the run must hold; None accepts any.
        device: where to put the weights (``"cpu"``, ``"cuda"``, …).
    """
    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir, model)
    module = build_model(cfg)
    load_weights(module, run_dir / WEIGHTS_FILE, cfg.model)
    return module.to(device).eval()


def load_controller(run_dir: str | Path, device: str = "cpu") -> Any:
    """The `Controller` a training run's folder describes, whatever model it holds, that an
    exported ``.onnx`` file holds (`orchardnav.models.onnx_runtime`), or a built-in reference
    controller ``builtin:NAME`` names (`orchardnav.models.builtin`)."""
    from orchardnav.models.builtin import builtin_controller, is_builtin
    from orchardnav.models.onnx_runtime import is_onnx_file, load_onnx_controller

    if is_builtin(run_dir):
        return builtin_controller(str(run_dir))
    if is_onnx_file(run_dir):
        return load_onnx_controller(run_dir, device=device)
    name = read_run_config(run_dir).model
    spec = get_model(name)
    if spec.load_controller is None:
        raise OrchardNavError(f"{run_dir}: a {name!r} run does not fly on its own")
    return spec.load_controller(run_dir, device=device)
