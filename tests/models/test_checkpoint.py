"""Checkpoints: round trip, and clear errors for corrupt files and other architectures."""

from __future__ import annotations

import pytest
import torch

from orchardnav.config import to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import (
    Provenance,
    RunConfig,
    git_commit,
    load_weights,
    read_provenance,
    read_run_config,
    read_weights,
    save_weights,
    write_provenance,
    write_run_config,
)
from orchardnav.models.policy import LatentPolicy, PolicyConfig
from orchardnav.models.registry import load_model

torch.set_num_threads(1)

CFG = PolicyConfig(latent_dim=8, hidden=(16,))


def _run(tmp_path):
    torch.manual_seed(0)
    policy = LatentPolicy(CFG)
    policy.normalizer.fit(torch.randn(20, 6))
    save_weights(policy, tmp_path / "model.safetensors", "latent_policy")
    write_run_config(tmp_path, RunConfig("latent_policy", to_dict(CFG), {"epochs": 3}))
    return policy


def test_round_trip_keeps_weights_and_normalisation(tmp_path):
    policy = _run(tmp_path)
    loaded = load_model(tmp_path, "latent_policy")
    assert isinstance(loaded, LatentPolicy) and loaded.cfg == CFG
    for k, v in policy.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k
    assert read_run_config(tmp_path).train == {"epochs": 3}


def test_provenance_round_trip(tmp_path):
    prov = Provenance(dataset="/d", train_episodes=(0, 2), val_episodes=(1,), git_commit="abc")
    write_provenance(tmp_path, prov)
    assert read_provenance(tmp_path) == prov


def test_git_commit_is_a_string():
    assert isinstance(git_commit(), str)


def test_another_architecture_is_refused_by_name(tmp_path):
    _run(tmp_path)
    with pytest.raises(OrchardNavError, match="'latent_policy' run, expected a 'vae' run"):
        load_model(tmp_path, "vae")
    from orchardnav.models.vae import VAE, VAEConfig

    vae = VAE(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 4, 4, 4)))
    with pytest.raises(OrchardNavError, match="holds weights of model 'latent_policy'"):
        load_weights(vae, tmp_path / "model.safetensors", "vae")


def test_same_name_other_sizes_is_refused_with_the_mismatch(tmp_path):
    _run(tmp_path)
    bigger = LatentPolicy(PolicyConfig(latent_dim=8, hidden=(32,)))
    with pytest.raises(OrchardNavError, match="shape mismatches"):
        load_weights(bigger, tmp_path / "model.safetensors", "latent_policy")


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_corrupt_weights_fail_clearly(tmp_path, damage):
    _run(tmp_path)
    path = tmp_path / "model.safetensors"
    data = path.read_bytes()
    path.write_bytes({"truncate": data[: len(data) // 2], "garbage": b"\x00" * 64, "empty": b""}
                     [damage])
    with pytest.raises(OrchardNavError, match="model.safetensors"):
        read_weights(path)


def test_missing_and_broken_run_folders(tmp_path):
    with pytest.raises(OrchardNavError, match="run folder not found"):
        read_run_config(tmp_path / "nope")
    with pytest.raises(OrchardNavError, match="not a training run"):
        read_run_config(tmp_path)
    (tmp_path / "config.yaml").write_text("model: [unclosed")
    with pytest.raises(OrchardNavError, match="not valid YAML"):
        read_run_config(tmp_path)
    (tmp_path / "config.yaml").write_text("format: 99\nmodel: vae\nmodel_config: {}\n")
    with pytest.raises(OrchardNavError, match="newer"):
        read_run_config(tmp_path)
    with pytest.raises(OrchardNavError, match="weights file not found"):
        read_weights(tmp_path / "model.safetensors")
