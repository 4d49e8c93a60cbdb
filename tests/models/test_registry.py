"""The model registry: names → config class and factory."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from orchardnav.errors import OrchardNavError
from orchardnav.models import registry

torch.set_num_threads(1)

MINE = ("vae", "latent_policy", "vae_controller")


def test_the_project_models_are_registered():
    assert set(MINE) <= set(registry.available_models())


@pytest.mark.parametrize("name", MINE)
def test_each_builds_from_its_default_config(name):
    spec = registry.get_model(name)
    assert dataclasses.is_dataclass(spec.config_cls)
    model = registry.make_model(name)
    assert isinstance(model, torch.nn.Module)


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(OrchardNavError, match="vae_controller"):
        registry.get_model("no_such_model")


def test_wrong_config_type_is_refused():
    from orchardnav.models.policy import PolicyConfig

    with pytest.raises(TypeError, match="VAEConfig"):
        registry.make_model("vae", PolicyConfig())


def test_a_name_cannot_be_taken_twice():
    @dataclasses.dataclass(frozen=True)
    class Cfg:
        pass

    def factory(cfg):
        return torch.nn.Identity()

    registry.register_model("test_only_model", Cfg, factory)
    registry.register_model("test_only_model", Cfg, factory)  # a re-import is fine
    with pytest.raises(ValueError, match="already registered"):
        registry.register_model("test_only_model", Cfg, lambda cfg: None)
    registry._REGISTRY.pop("test_only_model")


def test_a_model_that_does_not_fly_has_no_controller(tmp_path):
    from orchardnav.config import to_dict
    from orchardnav.models.checkpoint import RunConfig, write_run_config
    from orchardnav.models.vae import VAEConfig

    write_run_config(tmp_path, RunConfig("vae", to_dict(VAEConfig())))
    with pytest.raises(OrchardNavError, match="does not fly"):
        registry.load_controller(tmp_path)
