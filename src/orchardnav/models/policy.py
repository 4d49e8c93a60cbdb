"""The latent policy: (VAE latent ⊕ drone state) → yaw-rate command (paper, Sec. 3.2.2).

An MLP with two hidden layers of 256 ReLU units and a tanh output, trained by MSE to the
pilot's command. The state is normalised inside the module by a `StateNormalizer` whose mean
and std are buffers, so they travel in the checkpoint with the weights.

With ``PolicyConfig.history`` > 1 the policy has a short memory: it reads this tick's latent
and ``history - 1`` earlier ones, ``history_stride`` ticks apart, stacked (the paper: none).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from orchardnav.keys import STATE_DIM, STATE_FLIP_SIGN, STATE_NAMES


@dataclass(frozen=True)
class PolicyConfig:
    """Sizes of the latent policy; the defaults are the paper's."""

    latent_dim: int = 256
    """Size of the VAE latent it reads (must equal the VAE's)."""
    state_dim: int = STATE_DIM
    """Size of the drone state vector (``keys.STATE_NAMES``)."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths (paper: two of 256)."""
    state_inputs: tuple[str, ...] = STATE_NAMES
    """State entries the policy sees (``keys.STATE_NAMES``; the paper: all). The others are
    zeroed after normalisation, so the weights keep their shape."""
    ensemble: int = 1
    """Independently initialised MLPs whose commands are averaged (paper: 1). Each is fitted
    to the pilot's command on its own; the mean is what flies."""
    history: int = 1
    """Latents the policy reads: this tick's and ``history - 1`` earlier ones (paper: 1, no
    memory). A flight's first ticks repeat its first frame where no earlier one exists."""
    history_stride: int = 15
    """Ticks between the remembered latents (15 at 30 Hz: 0.5 s)."""

    def __post_init__(self) -> None:
        if self.history < 1:
            raise ValueError(f"history must be >= 1, got {self.history}")
        if self.history_stride < 1:
            raise ValueError(f"history_stride must be >= 1, got {self.history_stride}")
        if self.ensemble < 1:
            raise ValueError(f"ensemble must be >= 1, got {self.ensemble}")
        unknown = set(self.state_inputs) - set(STATE_NAMES)
        if unknown:
            raise ValueError(f"state_inputs {sorted(unknown)} unknown; expected some of {STATE_NAMES}")
        if self.latent_dim < 1:
            raise ValueError(f"latent_dim must be >= 1, got {self.latent_dim}")
        if self.state_dim < 0:
            raise ValueError(f"state_dim must be >= 0, got {self.state_dim}")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden must be one or more positive widths, got {self.hidden}")

    @property
    def history_offsets(self) -> tuple[int, ...]:
        """How many ticks back each stacked latent is, newest first: (0, stride, 2·stride, …)."""
        return tuple(j * self.history_stride for j in range(self.history))


class StateNormalizer(nn.Module):
    """``(state - mean) / std`` with the statistics as buffers (saved with the weights)."""

    def __init__(self, dim: int = STATE_DIM, eps: float = 1e-6) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    @torch.no_grad()
    def fit(self, states: torch.Tensor, mirror: bool = False) -> None:
        """Set mean/std from (N, dim) states; ``mirror`` also counts their flipped copies.

        With flip augmentation the policy sees mirrored states too, so the statistics are
        taken over both (roll, body_vy and yaw_rate then have mean 0).
        """
        states = states.float().reshape(-1, self.mean.shape[0])
        if mirror:
            sign = torch.tensor(STATE_FLIP_SIGN, dtype=states.dtype)
            states = torch.cat([states, states * sign])
        if states.shape[0] == 0:
            raise ValueError("cannot fit a StateNormalizer on zero states")
        self.mean.copy_(states.mean(0))
        std = states.std(0, unbiased=False) if states.shape[0] > 1 else torch.ones_like(self.std)
        self.std.copy_(std.clamp_min(self.eps))  # a constant channel (height held) stays finite

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """state: (B, dim) → (B, dim) normalised."""
        return (state - self.mean) / self.std


class LatentPolicy(nn.Module):
    """MLP from the latent and the normalised state to a command in [-1, 1] (or the mean of
    ``cfg.ensemble`` such MLPs)."""

    def __init__(self, cfg: PolicyConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or PolicyConfig()
        self.normalizer = StateNormalizer(self.cfg.state_dim)

        def mlp() -> nn.Sequential:
            layers: list[nn.Module] = []
            width = self.cfg.latent_dim * self.cfg.history + self.cfg.state_dim
            for h in self.cfg.hidden:
                layers += [nn.Linear(width, h), nn.ReLU()]
                width = h
            return nn.Sequential(*layers, nn.Linear(width, 1), nn.Tanh())

        # One MLP keeps the paper's parameter names (mlp.0.weight, …).
        self.mlp: nn.Module = mlp() if self.cfg.ensemble == 1 else nn.ModuleList(
            mlp() for _ in range(self.cfg.ensemble))
        keep = [name in self.cfg.state_inputs for name in STATE_NAMES][: self.cfg.state_dim]
        self.register_buffer("state_mask", torch.tensor(keep, dtype=torch.float32), persistent=False)

    def member_commands(self, z: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """z: (B, history·latent_dim), the latents stacked newest first (`history_offsets`),
        state: (B, state_dim) raw → (K, B) each member's command."""
        s = self.normalizer(state.to(z.dtype)) * self.state_mask.to(z.dtype)  # (B, 6)
        x = torch.cat([z, s], dim=-1)  # (B, H·L + 6)
        members = [self.mlp] if isinstance(self.mlp, nn.Sequential) else list(self.mlp)
        return torch.stack([m(x).squeeze(-1) for m in members])

    def forward(self, z: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """z: (B, history·latent_dim), state: (B, state_dim) raw → (B,) command in [-1, 1]."""
        return self.member_commands(z, state).mean(0)


def policy_loss(
    pred: torch.Tensor, command: torch.Tensor, weight: torch.Tensor | None = None
) -> dict[str, torch.Tensor]:
    """MSE to the pilot's command (paper, Eq. 2); pred (B,), or (K, B) for an ensemble's
    members, each fitted on its own (the mean of their MSEs); ``weight`` (B,): a weighted mean."""
    err = (pred.float() - command.float()) ** 2
    if weight is None:
        mse = torch.mean(err)
    else:
        w = weight.float().expand_as(err)
        mse = (err * w).sum() / w.sum()
    return {"loss": mse, "mse": mse}

