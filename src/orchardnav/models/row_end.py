"""The row-end detector: camera frame → the probability that the row ends within a few metres.

A frozen VAE encoder (μ) and a small MLP head with a sigmoid output, fitted on the imitation
loop's frames labelled from the simulator's geometry (`orchardnav.imitation.row_end`). In
flight, `RowEndDetector.update` raises its flag once the probability has stayed at or above
the threshold for ``confirm_ticks`` ticks in a row; the flag stays up until `reset` (a new row).
Nothing privileged is read: only the camera frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from orchardnav.keys import OBS_IMAGE
from orchardnav.models.checkpoint import load_component, save_component
from orchardnav.models.vae import Encoder, VAEConfig, frame_to_model

NAME = "row_end_detector"
"""Model name of a row-end detector run folder."""


@dataclass(frozen=True)
class RowEndConfig:
    """The detector's sizes and its decision rule."""

    vae: VAEConfig = field(default_factory=VAEConfig)
    """The VAE whose encoder reads the frame."""
    hidden: tuple[int, ...] = (64,)
    """Hidden widths of the head (ReLU)."""
    horizon_m: float = 3.0
    """A frame is labelled *row end* when the row's last tree is at most this far ahead along
    the row (or behind the drone), m."""
    threshold: float = 0.5
    """Probability at or above which a tick counts toward the flag."""
    confirm_ticks: int = 15
    """Ticks in a row at or above ``threshold`` that raise the flag (15 at 30 Hz: 0.5 s)."""

    def __post_init__(self) -> None:
        if not self.horizon_m > 0:
            raise ValueError(f"horizon_m must be > 0, got {self.horizon_m}")
        if not 0.0 <= self.threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {self.threshold}")
        if self.confirm_ticks < 1:
            raise ValueError(f"confirm_ticks must be >= 1, got {self.confirm_ticks}")
        if any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden widths must be positive, got {self.hidden}")


def row_end_head(latent_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """MLP (B, L) → (B, 1) logit."""
    layers: list[nn.Module] = []
    width = latent_dim
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, 1))


class RowEndDetector(nn.Module):
    """Frame → P(row end within ``horizon_m``), and a debounced flag over a row's ticks."""

    def __init__(self, cfg: RowEndConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or RowEndConfig()
        self.encoder = Encoder(self.cfg.vae)
        self.head = row_end_head(self.cfg.vae.latent_dim, self.cfg.hidden)
        self._run = 0
        self.flagged = False
        self.eval()

    @property
    def device(self) -> torch.device:
        """Where the weights are."""
        return next(self.parameters()).device

    def with_threshold(self, threshold: float, confirm_ticks: int | None = None) -> RowEndDetector:
        """This detector deciding at ``threshold`` (a new config, same weights)."""
        self.cfg = dataclasses.replace(self.cfg, threshold=float(threshold),
                                       confirm_ticks=confirm_ticks or self.cfg.confirm_ticks)
        return self

    def probabilities_of_latents(self, mu: torch.Tensor) -> torch.Tensor:
        """mu: (B, L) → (B,) probabilities."""
        return torch.sigmoid(self.head(mu).squeeze(-1))

    @torch.inference_mode()
    def probability(self, obs: Mapping[str, np.ndarray]) -> float:
        """P(row end) of one observation's frame (uint8 (H, W, 3), any size)."""
        image = frame_to_model(np.asarray(obs[OBS_IMAGE]), self.cfg.vae.image_size, self.device)
        mu, _ = self.encoder(image)
        return float(self.probabilities_of_latents(mu)[0])

    def reset(self) -> None:
        """A new row: lower the flag."""
        self._run, self.flagged = 0, False

    def update(self, obs: Mapping[str, np.ndarray]) -> bool:
        """Watch one tick of a row; True once the row's end is confirmed (and from then on)."""
        if not self.flagged:
            self._run = self._run + 1 if self.probability(obs) >= self.cfg.threshold else 0
            self.flagged = self._run >= self.cfg.confirm_ticks
        return self.flagged


def first_flag(probabilities: np.ndarray, threshold: float, confirm_ticks: int) -> int | None:
    """Index of the tick where `RowEndDetector.update` would first raise its flag over (N,)
    per-tick probabilities, or None."""
    run = 0
    for i, p in enumerate(np.asarray(probabilities, dtype=np.float64)):
        run = run + 1 if p >= threshold else 0
        if run >= confirm_ticks:
            return i
    return None


def save_row_end(detector: RowEndDetector, run_dir: str | Path, extra: dict[str, Any] | None = None,
                 train: dict[str, Any] | None = None) -> Path:
    """Write ``detector`` as a run folder (`checkpoint.save_component`)."""
    return save_component(detector, run_dir, NAME, extra, train)


def load_row_end(run_dir: str | Path, device: str = "cpu") -> RowEndDetector:
    """The detector of a run folder (``orchardnav mission row-end``), in eval mode on ``device``."""
    detector = load_component(run_dir, NAME, RowEndConfig, RowEndDetector, device)
    detector.reset()
    return detector
