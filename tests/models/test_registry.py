"""The model registry: one table of names → config class, factory and controller loader."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from orchardnav.config import to_dict
from orchardnav.controller import Controller
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models import checkpoint, registry
from orchardnav.models.checkpoint import WEIGHTS_FILE, RunConfig, save_weights, write_run_config
from orchardnav.models.dronet import DroNetConfig
from orchardnav.models.features import Ross2013FeatureConfig
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.ross2013 import Ross2013Config
from orchardnav.models.vae import VAEConfig
from orchardnav.models.vae_controller import VAEControllerConfig

torch.set_num_threads(1)

NAMES = [e.name for e in registry.MODELS]
FLYING = [e.name for e in registry.MODELS if e.load_controller]

_TINY_VAE = VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 4, 4, 4))
TINY: dict[str, object] = {
    "vae": _TINY_VAE,
    "latent_policy": PolicyConfig(latent_dim=8, hidden=(16,)),
    "vae_controller": VAEControllerConfig(_TINY_VAE, PolicyConfig(latent_dim=8, hidden=(16,))),
    "ross2013": Ross2013Config(Ross2013FeatureConfig(image_size=32, grid=(2, 2))),
    "dronet": DroNetConfig(image_size=32, widths=(4, 4, 4)),
}
"""Small sizes where a config allows them; ``dronet-pretrained`` has its one architecture."""


def test_the_table_holds_unique_names_and_valid_entries():
    assert len(set(NAMES)) == len(NAMES)
    assert registry.available_models() == sorted(NAMES)
    for entry in registry.MODELS:
        assert entry.kind in registry.KINDS and entry.description, entry.name
    assert set(TINY) <= set(NAMES)


def test_controllers_and_baselines_come_from_the_table():
    assert registry.CONTROLLERS == ("vae", "ross2013", "dronet", "dronet-pretrained")
    assert registry.BASELINES == ("ross2013", "dronet", "dronet-pretrained")
    assert registry.controller_entry("vae").name == "vae_controller"
    for name in registry.CONTROLLERS:
        entry = registry.controller_entry(name)
        assert entry.load_controller and entry.kind != "component", name
        assert registry.controller_help(name) == entry.description != "", name
    for name in registry.BASELINES:
        assert registry.controller_entry(name).kind == "baseline"
        assert registry.controller_entry(name).name == name  # also its model name
    with pytest.raises(OrchardNavError, match="dronet-pretrained"):
        registry.controller_help("resnet50")


def test_an_entry_that_flies_needs_a_loader_and_a_controller_name():
    with pytest.raises(ValueError, match="exactly when it flies"):
        registry.ModelEntry("x", "m:C", "m:F", "baseline", "x", load_controller="m:load")
    with pytest.raises(ValueError, match="exactly when it flies"):
        registry.ModelEntry("x", "m:C", "m:F", "component", "x", controller="x")
    with pytest.raises(ValueError, match="kind"):
        registry.ModelEntry("x", "m:C", "m:F", "robot", "x")


@pytest.mark.parametrize("name", NAMES)
def test_each_builds_from_its_default_config(name):
    spec = registry.get_model(name)
    assert dataclasses.is_dataclass(spec.config_cls) and spec.name == name
    assert (spec.load_controller is None) == (name not in FLYING)
    model = registry.make_model(name)
    assert isinstance(model, torch.nn.Module)


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(OrchardNavError, match="vae_controller"):
        registry.get_model("no_such_model")


def test_wrong_config_type_is_refused():
    with pytest.raises(TypeError, match="VAEConfig"):
        registry.make_model("vae", PolicyConfig())


def test_listing_imports_no_model_module():
    code = (
        "import sys\n"
        "from orchardnav.models import registry\n"
        "registry.available_models(), registry.controller_help('dronet'), registry.BASELINES\n"
        "loaded = [e.factory.partition(':')[0] for e in registry.MODELS]\n"
        "loaded = [m for m in loaded if m in sys.modules]\n"
        "assert not loaded, loaded\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def _imports(module) -> list[str]:
    """Every module ``module``'s source imports (``from a import b`` counts as ``a`` and
    ``a.b``), at any depth (function-level imports too)."""
    tree = ast.parse(Path(inspect.getfile(module)).read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            names.append(node.module or "")
            names += [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    return names


def test_checkpoint_imports_nothing_from_models():
    imported = _imports(checkpoint)
    assert not [m for m in imported if m.startswith("orchardnav.models")], imported


def test_no_model_module_imports_the_registry():
    modules = {e.factory.partition(":")[0] for e in registry.MODELS}
    for name in sorted(modules):
        assert "orchardnav.models.registry" not in _imports(importlib.import_module(name)), name


def _obs() -> dict:
    rng = np.random.default_rng(0)
    return {
        OBS_IMAGE: rng.integers(0, 256, (48, 64, 3), dtype=np.uint8),
        OBS_STATE: np.zeros(STATE_DIM, np.float32),
    }


@pytest.mark.parametrize("name", FLYING)
def test_each_flying_model_round_trips_through_load_controller(name, tmp_path):
    spec = registry.get_model(name)
    cfg = TINY.get(name, spec.config_cls())
    torch.manual_seed(0)
    model = registry.make_model(name, cfg)
    save_weights(model, tmp_path / WEIGHTS_FILE, name)
    write_run_config(tmp_path, RunConfig(name, to_dict(cfg)))
    ctrl = registry.load_controller(tmp_path)
    assert isinstance(ctrl, Controller)
    loaded = ctrl.state_dict() if isinstance(ctrl, torch.nn.Module) else ctrl.model.state_dict()
    for key, value in model.state_dict().items():
        assert torch.equal(loaded[key], value), key
    ctrl.reset()
    assert -1.0 <= ctrl.select_action(_obs()) <= 1.0
    assert registry.load_model(tmp_path, name).training is False


def test_a_model_that_does_not_fly_has_no_controller(tmp_path):
    write_run_config(tmp_path, RunConfig("vae", to_dict(VAEConfig())))
    with pytest.raises(OrchardNavError, match="does not fly"):
        registry.load_controller(tmp_path)
