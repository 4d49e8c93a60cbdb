"""The β-VAE that compresses a camera frame into the latent the policy reads (paper, Sec. 3.2.1).

Architecture as the authors' field code (``REFERENCE.md``): five stride-2 3×3 convs
3→32→64→128→256→512 with LeakyReLU(0.2) and batch norm on all but the first; the final
``(512, s/32, s/32)`` map is flattened into two linear heads, μ and log σ². The decoder mirrors
it: linear → ``(512, s/32, s/32)``, five 4×4 stride-2 transposed convs 512→256→128→64→32→3 with
batch norm + ReLU between and tanh at the end. Images are in [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

N_STAGES = 5
"""Stride-2 stages in the encoder and the decoder: the image side must divide by 2**5 = 32."""


@dataclass(frozen=True)
class VAEConfig:
    """Sizes of the VAE; the defaults are the paper's."""

    image_size: int = 128
    """Side of the square input image, px (paper: 128); a multiple of 32."""
    in_channels: int = 3
    """Image channels (RGB)."""
    latent_dim: int = 256
    """Size of the latent z (paper: 256)."""
    channels: tuple[int, ...] = (32, 64, 128, 256, 512)
    """Output channels of the five encoder convs; the decoder runs them in reverse."""
    leaky_slope: float = 0.2
    """Negative slope of the encoder's LeakyReLU."""

    def __post_init__(self) -> None:
        if self.image_size < 32 or self.image_size % 32:
            raise ValueError(f"image_size must be a positive multiple of 32, got {self.image_size}")
        if self.in_channels < 1:
            raise ValueError(f"in_channels must be >= 1, got {self.in_channels}")
        if self.latent_dim < 1:
            raise ValueError(f"latent_dim must be >= 1, got {self.latent_dim}")
        if len(self.channels) != N_STAGES or any(c < 1 for c in self.channels):
            raise ValueError(f"channels must be {N_STAGES} positive ints, got {self.channels}")
        if not 0.0 <= self.leaky_slope < 1.0:
            raise ValueError(f"leaky_slope must be in [0, 1), got {self.leaky_slope}")

    @property
    def feature_side(self) -> int:
        """Side of the encoder's last feature map, px."""
        return self.image_size // 2**N_STAGES


class VAEOutput(NamedTuple):
    """What a forward pass gives: the reconstruction and the posterior."""

    recon: torch.Tensor
    """(B, C, H, W) reconstruction in [-1, 1]."""
    mu: torch.Tensor
    """(B, latent_dim) posterior mean."""
    logvar: torch.Tensor
    """(B, latent_dim) posterior log variance."""
    z: torch.Tensor
    """(B, latent_dim) the sample that was decoded."""


class Encoder(nn.Module):
    """Image in [-1, 1] → (μ, log σ²)."""

    def __init__(self, cfg: VAEConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = cfg.in_channels
        for i, c_out in enumerate(cfg.channels):
            first = i == 0
            layers.append(nn.Conv2d(c_in, c_out, 3, stride=2, padding=1, bias=first))
            if not first:  # batch norm on every conv but the first, as the authors'
                layers.append(nn.BatchNorm2d(c_out))
            layers.append(nn.LeakyReLU(cfg.leaky_slope))
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        flat = cfg.channels[-1] * cfg.feature_side**2
        self.fc_mu = nn.Linear(flat, cfg.latent_dim)
        self.fc_logvar = nn.Linear(flat, cfg.latent_dim)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, C, S, S) in [-1, 1] → μ, log σ²: (B, latent_dim) each."""
        h = self.convs(x).flatten(1)  # (B, 512 * s * s)
        return self.fc_mu(h), self.fc_logvar(h)


class Decoder(nn.Module):
    """Latent → image in [-1, 1]."""

    def __init__(self, cfg: VAEConfig) -> None:
        super().__init__()
        self.shape = (cfg.channels[-1], cfg.feature_side, cfg.feature_side)
        self.fc = nn.Linear(cfg.latent_dim, cfg.channels[-1] * cfg.feature_side**2)
        outs = [*reversed(cfg.channels[:-1]), cfg.in_channels]  # 256, 128, 64, 32, 3
        layers: list[nn.Module] = []
        c_in = cfg.channels[-1]
        for i, c_out in enumerate(outs):
            last = i == len(outs) - 1
            layers.append(nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=last))
            layers += [nn.Tanh()] if last else [nn.BatchNorm2d(c_out), nn.ReLU()]
            c_in = c_out
        self.deconvs = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """z: (B, latent_dim) → (B, C, S, S) in [-1, 1]."""
        h = self.fc(z).view(z.shape[0], *self.shape)  # (B, 512, s, s)
        return self.deconvs(h)


class VAE(nn.Module):
    """β-VAE over square RGB frames in [-1, 1]."""

    def __init__(self, cfg: VAEConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or VAEConfig()
        self.encoder = Encoder(self.cfg)
        self.decoder = Decoder(self.cfg)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, C, S, S) in [-1, 1] → μ, log σ²: (B, latent_dim)."""
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z: (B, latent_dim) → (B, C, S, S) in [-1, 1]."""
        return self.decoder(z)

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> VAEOutput:
        """Encode, sample z by the reparameterisation trick, decode."""
        mu, logvar = self.encode(x)
        z = reparameterize(mu, logvar, generator)
        return VAEOutput(self.decode(z), mu, logvar, z)


def reparameterize(
    mu: torch.Tensor, logvar: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """z = μ + σ·ε, ε ~ N(0, I); (B, L) → (B, L). ``generator`` must live on μ's device."""
    eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
    return mu + torch.exp(0.5 * logvar) * eps


def reconstruction_loss(recon: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Squared error summed over each image, averaged over the batch (the authors' loss)."""
    diff = recon.float() - target.float()
    return diff.pow(2).sum() / target.shape[0]


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(μ, σ²) ‖ N(0, I)) summed over the latent, averaged over the batch."""
    mu, logvar = mu.float(), logvar.float()
    return -0.5 * torch.sum(1.0 + logvar - mu.pow(2) - logvar.exp()) / mu.shape[0]


def vae_losses(
    out: VAEOutput, target: torch.Tensor, beta: float = 3.0
) -> dict[str, torch.Tensor]:
    """The paper's Eq. (1): ``loss = recon + β·KL`` (β = 3), with both terms for logging."""
    recon = reconstruction_loss(out.recon, target)
    kl = kl_divergence(out.mu, out.logvar)
    return {"loss": recon + beta * kl, "recon": recon, "kl": kl}


def to_model_range(images: torch.Tensor) -> torch.Tensor:
    """uint8 [0, 255] or float [0, 1] images → float [-1, 1] (what the VAE reads)."""
    if images.dtype == torch.uint8:
        images = images.float() / 255.0
    return images * 2.0 - 1.0


def frame_to_model(image: np.ndarray, size: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """uint8 (H, W, 3) camera frame, any size → (1, 3, size, size) in [-1, 1] on ``device``.

    The resize is uint8 bilinear with antialiasing on the CPU: the very resize the training
    frames had (`orchardnav.data.cache.resize_frame`), so a model sees what it was fitted on.
    """
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {image.shape}")
    if not (image.flags.writeable and image.flags.c_contiguous):
        image = np.array(image)  # torch wants a writable array (dataset frames are not)
    x = torch.from_numpy(image).permute(2, 0, 1)[None]  # (1, 3, H, W)
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True,
                          align_corners=False)  # (1, 3, S, S) uint8
    return to_model_range(x.to(device))  # (1, 3, S, S) in [-1, 1]


def resize_images(images: torch.Tensor, size: int) -> torch.Tensor:
    """(B, C, H, W) float → (B, C, size, size), bilinear with antialiasing when shrinking."""
    if images.shape[-2:] == (size, size):
        return images
    return F.interpolate(images, size=(size, size), mode="bilinear", antialias=True)

