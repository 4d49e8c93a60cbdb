"""The VAE: the authors' architecture, shapes, ranges and the paper's loss."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from orchardnav.models.vae import (
    VAE,
    VAEConfig,
    kl_divergence,
    reconstruction_loss,
    reparameterize,
    resize_images,
    to_model_range,
    vae_losses,
)

torch.set_num_threads(1)

SMALL = VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8))


def test_default_architecture_is_the_authors():
    vae = VAE()
    convs = [m for m in vae.encoder.modules() if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels) for c in convs] == [
        (3, 32), (32, 64), (64, 128), (128, 256), (256, 512)
    ]
    assert all(c.kernel_size == (3, 3) and c.stride == (2, 2) for c in convs)
    assert sum(isinstance(m, nn.BatchNorm2d) for m in vae.encoder.modules()) == 4
    leaky = [m for m in vae.encoder.modules() if isinstance(m, nn.LeakyReLU)]
    assert len(leaky) == 5 and all(m.negative_slope == 0.2 for m in leaky)
    assert vae.encoder.fc_mu.in_features == 512 * 4 * 4 == 8192
    assert vae.encoder.fc_mu.out_features == vae.encoder.fc_logvar.out_features == 256
    deconvs = [m for m in vae.decoder.modules() if isinstance(m, nn.ConvTranspose2d)]
    assert [(d.in_channels, d.out_channels) for d in deconvs] == [
        (512, 256), (256, 128), (128, 64), (64, 32), (32, 3)
    ]
    assert all(d.kernel_size == (4, 4) and d.stride == (2, 2) for d in deconvs)
    assert isinstance(list(vae.decoder.deconvs)[-1], nn.Tanh)


def test_forward_shapes_and_range_at_128():
    vae = VAE().eval()
    x = torch.rand(2, 3, 128, 128) * 2 - 1
    with torch.no_grad():
        out = vae(x)
    assert out.recon.shape == x.shape
    assert out.mu.shape == out.logvar.shape == out.z.shape == (2, 256)
    assert out.recon.abs().max() <= 1.0


@pytest.mark.parametrize("size", [32, 64, 96])
def test_configurable_image_size(size):
    cfg = VAEConfig(image_size=size, latent_dim=8, channels=(4, 4, 8, 8, 8))
    out = VAE(cfg)(torch.zeros(3, 3, size, size))
    assert out.recon.shape == (3, 3, size, size) and out.mu.shape == (3, 8)


def test_reconstruction_loss_is_summed_per_image_mean_over_batch():
    target = torch.zeros(4, 3, 8, 8)
    recon = torch.full_like(target, 0.5)
    assert reconstruction_loss(recon, target).item() == pytest.approx(3 * 8 * 8 * 0.25)


def test_kl_is_zero_at_the_prior_and_matches_the_closed_form():
    assert kl_divergence(torch.zeros(2, 5), torch.zeros(2, 5)).item() == 0.0
    mu, logvar = torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 1.0]])
    want = 0.5 * (1.0 + (torch.e - 1.0 - 1.0))  # per dim: (mu² + σ² - 1 - log σ²) / 2
    assert kl_divergence(mu, logvar).item() == pytest.approx(want)


def test_vae_losses_weights_kl_by_beta():
    vae = VAE(SMALL)
    x = torch.rand(2, 3, 32, 32) * 2 - 1
    out = vae(x, torch.Generator().manual_seed(0))
    losses = vae_losses(out, x, beta=3.0)
    assert losses["loss"].item() == pytest.approx((losses["recon"] + 3 * losses["kl"]).item())
    losses["loss"].backward()
    assert all(p.grad is not None for p in vae.parameters())


def test_reparameterize_is_seeded_and_mean_at_zero_variance():
    mu = torch.randn(3, 4)
    a = reparameterize(mu, torch.zeros(3, 4), torch.Generator().manual_seed(1))
    b = reparameterize(mu, torch.zeros(3, 4), torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert torch.allclose(reparameterize(mu, torch.full((3, 4), -80.0)), mu)


def test_image_helpers():
    img = torch.tensor([0, 255], dtype=torch.uint8).view(1, 1, 1, 2)
    assert to_model_range(img).flatten().tolist() == [-1.0, 1.0]
    assert resize_images(torch.rand(1, 3, 48, 64), 32).shape == (1, 3, 32, 32)


@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [({"image_size": 100}, "100"), ({"latent_dim": 0}, "0"), ({"channels": (1, 2)}, "(1, 2)"),
     ({"leaky_slope": -0.1}, "-0.1")],
)
def test_config_rejects_bad_values(kwargs, bad):
    with pytest.raises(ValueError, match=__import__("re").escape(bad)):
        VAEConfig(**kwargs)
