"""The latent policy and its state normaliser."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from orchardnav.keys import STATE_DIM, STATE_FLIP_SIGN
from orchardnav.models.policy import LatentPolicy, PolicyConfig, StateNormalizer, policy_loss

torch.set_num_threads(1)


def test_default_architecture_is_the_papers():
    policy = LatentPolicy()
    linears = [m for m in policy.mlp if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [
        (256 + STATE_DIM, 256), (256, 256), (256, 1)
    ]
    assert sum(isinstance(m, nn.ReLU) for m in policy.mlp) == 2
    assert isinstance(policy.mlp[-1], nn.Tanh)


def test_output_shape_and_range():
    policy = LatentPolicy(PolicyConfig(latent_dim=8, hidden=(16,)))
    out = policy(torch.randn(5, 8) * 100, torch.randn(5, STATE_DIM) * 100)
    assert out.shape == (5,) and out.abs().max() <= 1.0


def test_normalizer_fit_and_buffers_in_state_dict():
    norm = StateNormalizer()
    states = torch.randn(100, STATE_DIM) * 3 + 2
    states[:, 5] = 1.8  # height held constant: std clamps, stays finite
    norm.fit(states)
    out = norm(states)
    assert torch.allclose(out[:, :5].mean(0), torch.zeros(5), atol=1e-5)
    assert torch.isfinite(out).all()
    assert {"mean", "std"} <= set(norm.state_dict())


def test_normalizer_mirror_centres_the_flipped_channels():
    norm = StateNormalizer()
    norm.fit(torch.randn(50, STATE_DIM) + 1.0, mirror=True)
    flipped = [i for i, s in enumerate(STATE_FLIP_SIGN) if s < 0]
    assert torch.allclose(norm.mean[flipped], torch.zeros(len(flipped)), atol=1e-6)


def test_policy_loss_is_mse():
    losses = policy_loss(torch.tensor([0.0, 1.0]), torch.tensor([1.0, 1.0]))
    assert losses["loss"].item() == pytest.approx(0.5)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match=r"\(\)"):
        PolicyConfig(hidden=())
    with pytest.raises(ValueError, match="-1"):
        PolicyConfig(latent_dim=-1)


def test_a_memory_policy_stacks_its_latents_and_rejects_bad_history():
    cfg = PolicyConfig(latent_dim=8, hidden=(16,), history=4, history_stride=5)
    assert cfg.history_offsets == (0, 5, 10, 15)
    policy = LatentPolicy(cfg)
    assert policy.mlp[0].in_features == 4 * 8 + cfg.state_dim
    assert policy(torch.zeros(3, 32), torch.zeros(3, cfg.state_dim)).shape == (3,)
    with pytest.raises(ValueError, match="history must"):
        PolicyConfig(history=0)
    with pytest.raises(ValueError, match="history_stride"):
        PolicyConfig(history_stride=0)
