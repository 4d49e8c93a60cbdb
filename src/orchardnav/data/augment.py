"""Batched image augmentation (paper, Sec. 3.2): colour jitter and a mirroring flip.

Brightness, contrast, saturation and sharpness are each scaled by a factor drawn uniformly
from ``[1 - j, 1 + j]`` per image; a horizontal flip with probability ``flip_p`` mirrors the
image, the state (by ``STATE_FLIP_SIGN``: roll, lateral speed and yaw rate change sign) and
negates the command. Everything runs on the tensors' device, one batch at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from orchardnav.errors import OrchardNavError
from orchardnav.keys import STATE_DIM, STATE_FLIP_SIGN

_GRAY = (0.299, 0.587, 0.114)
"""ITU-R 601 luma weights for R, G, B."""
_CPU_CHUNK_PIXELS = 8 * 128 * 128
"""Pixels per image channel × images per chunk on a CPU (≈ 1.5 MB of float32 RGB)."""


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation strengths."""

    brightness: float = 0.3
    """Brightness jitter j: intensity × U[1-j, 1+j]."""
    contrast: float = 0.3
    """Contrast jitter: blend with the image's mean grey by U[1-j, 1+j]."""
    saturation: float = 0.3
    """Saturation jitter: blend with the grey image by U[1-j, 1+j]."""
    sharpness: float = 0.5
    """Sharpness jitter: blend with a 3×3 smoothed image by U[1-j, 1+j]."""
    flip_p: float = 0.5
    """Probability of a horizontal flip (state mirrored, command negated)."""

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation", "sharpness"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} jitter must be in [0, 1], got {v}")
        if not 0.0 <= self.flip_p <= 1.0:
            raise ValueError(f"flip_p must be in [0, 1], got {self.flip_p}")


def _factors(n: int, j: float, gen: torch.Generator, device: torch.device) -> torch.Tensor:
    u = torch.rand(n, generator=gen, device=gen.device).to(device)
    return (1.0 - j + 2.0 * j * u).view(n, 1, 1, 1)  # (B, 1, 1, 1)


def _gray(x: torch.Tensor) -> torch.Tensor:
    """Luma of (B, 3, H, W) RGB → (B, 1, H, W)."""
    r, g, b = x[:, 0:1], x[:, 1:2], x[:, 2:3]
    return (r * _GRAY[0]).add_(g, alpha=_GRAY[1]).add_(b, alpha=_GRAY[2])


def _sharpness(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """Blend with PIL's 3×3 smoothing (centre 5, ring 1, /13) by ``f``; border pixels kept.

    ``blur + f (x - blur)`` with ``blur = (box3×3 + 4 x) / 13`` is
    ``x (f + 4 (1 - f) / 13) + box (1 - f) / 13``. The box sum is built from shifted adds
    over each image flattened (by 1 for columns, by W for rows): contiguous slices, far
    cheaper on a CPU than a depthwise convolution. Positions where a shift wraps across a
    row or a channel are borders, restored afterwards.

    Args:
        x: (B, 3, H, W) float, contiguous; modified in place.
        f: (B, 1, 1, 1) factors.
    """
    bsz, _, h, w = x.shape
    n = x[0].numel()
    flat = x.view(bsz, n)  # (B, 3·H·W)
    border = (x[..., 0, :].clone(), x[..., -1, :].clone(),
              x[..., :, 0].clone(), x[..., :, -1].clone())
    rows = flat[:, :-2] + flat[:, 1:-1]
    rows += flat[:, 2:]  # (B, n-2): sum of columns k..k+2
    box = rows[:, : -2 * w] + rows[:, w:-w]
    box += rows[:, 2 * w :]  # (B, n-2-2W): 3×3 sum centred at flat index k + 1 + W
    f = f.view(bsz, 1)
    inner = flat[:, 1 + w : n - 1 - w]
    inner.mul_(f + 4.0 * (1.0 - f) / 13.0).add_(box.mul_((1.0 - f) / 13.0))
    x[..., 0, :], x[..., -1, :], x[..., :, 0], x[..., :, -1] = border
    return x.clamp_(0.0, 1.0)


def augment_batch(
    images: torch.Tensor,
    states: torch.Tensor | None,
    commands: torch.Tensor | None,
    cfg: AugmentConfig,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """Augment a batch.

    Args:
        images: (B, 3, H, W) RGB, uint8 in [0, 255] or float in [0, 1].
        states: (B, 6) policy states as ``STATE_NAMES``, or None.
        commands: (B,) normalised yaw-rate commands, or None.
        cfg: strengths.
        generator: source of randomness (on any device; draws are moved to the images').

    Returns:
        (images float32 (B, 3, H, W) in [0, 1], states (B, 6) or None, commands (B,) or
        None), all on the images' device; the inputs are not modified.
    """
    if images.ndim != 4 or images.shape[1] != 3:
        raise OrchardNavError(f"images must be (B, 3, H, W), got {tuple(images.shape)}")
    b, device = images.shape[0], images.device
    if states is not None and tuple(states.shape) != (b, STATE_DIM):
        raise OrchardNavError(f"states must be ({b}, {STATE_DIM}), got {tuple(states.shape)}")
    if commands is not None and tuple(commands.shape) != (b,):
        raise OrchardNavError(f"commands must be ({b},), got {tuple(commands.shape)}")
    ones = torch.ones((b, 1, 1, 1), device=device)
    fb = _factors(b, cfg.brightness, generator, device) if cfg.brightness > 0 else ones
    fc = _factors(b, cfg.contrast, generator, device) if cfg.contrast > 0 else ones
    fs = _factors(b, cfg.saturation, generator, device) if cfg.saturation > 0 else ones
    fh = _factors(b, cfg.sharpness, generator, device) if cfg.sharpness > 0 else ones
    flip = (torch.rand(b, generator=generator, device=generator.device) < cfg.flip_p).to(device)
    scale = 1.0 / 255.0 if images.dtype == torch.uint8 else 1.0

    out = torch.empty(images.shape, dtype=torch.float32, device=device)
    # On a CPU the batch goes through in chunks that stay in cache: every step is a pass
    # over memory, and a whole batch (25 MB at 128×3×128×128) would stream from RAM each
    # time. On a GPU one chunk is the whole batch.
    step = b if device.type != "cpu" else max(1, _CPU_CHUNK_PIXELS // images[0, 0].numel())
    for lo in range(0, b, step):
        hi = min(b, lo + step)
        x = out[lo:hi]
        x.copy_(images[lo:hi])  # (b', 3, H, W) float32
        k = flip[lo:hi].nonzero().squeeze(1)
        if k.numel():
            x[k] = x[k].flip(-1)
        # Brightness then contrast, one affine map per image (x ↦ a x + c): brightness
        # scales by fb; contrast blends with the scaled image's mean grey by fc.
        a = scale * fb[lo:hi]
        if cfg.contrast > 0:
            mean = x.mean(dim=(2, 3))  # (b', 3)
            grey = (mean * torch.tensor(_GRAY, device=device)).sum(1).view(-1, 1, 1, 1)
            c = (1.0 - fc[lo:hi]) * a * grey
            a = a * fc[lo:hi]
            x.mul_(a).add_(c).clamp_(0.0, 1.0)
        else:
            x.mul_(a).clamp_(0.0, 1.0)
        if cfg.saturation > 0:
            # grey + fs (x - grey) = fs x + (1 - fs) grey
            g = fs[lo:hi]
            x.mul_(g).add_(_gray(x).mul_(1.0 - g)).clamp_(0.0, 1.0)
        if cfg.sharpness > 0 and x.shape[-1] >= 3 and x.shape[-2] >= 3:
            _sharpness(x, fh[lo:hi])
    x = out

    if states is not None:
        sign = torch.tensor(STATE_FLIP_SIGN, dtype=states.dtype, device=states.device)
        f = flip.to(states.device).view(b, 1)
        states = torch.where(f, states * sign, states)
    if commands is not None:
        commands = torch.where(flip.to(commands.device), -commands, commands)
    return x, states, commands
