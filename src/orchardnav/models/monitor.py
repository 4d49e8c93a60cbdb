"""`RiskMonitor`: how near the pilot is to taking over, from what the onboard computer has.

It reads the camera frame and the drone's state, never the simulator's geometry, and gives each
tick a risk score (higher: riskier). Four scores are computed side by side; ``cfg.score`` names
the one that raises the alarm, above ``cfg.threshold``:

* ``recon``: the VAE's reconstruction error of the frame (mean squared, model range [-1, 1]):
  how new the view is to the VAE;
* ``latent``: the mean Euclidean distance of the frame's latent μ to its ``knn`` nearest
  latents among the policy's training frames (``reference``): how far from what the policy
  learnt on;
* ``ensemble``: the standard deviation of the policy ensemble's member commands (normalised
  command units; 0 for one member): how much its members disagree;
* ``command``: |command| of the policy (normalised): how hard it steers;
* ``turn``: |the yaw rate integrated over the last ``turn_window`` ticks| (rad, from the state's
  gyro yaw rate): how far the drone has turned lately. Neither is a novelty score: they are the
  plain references a novelty score has to beat.

The monitor is fitted by `orchardnav.train.monitor` and judged against the pilot's take-overs
by `orchardnav.eval.monitor`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_NAMES
from orchardnav.models.checkpoint import load_component, save_component
from orchardnav.models.policy import LatentPolicy, PolicyConfig
from orchardnav.models.vae import VAE, VAEConfig, frame_to_model

YAW_RATE = STATE_NAMES.index("yaw_rate")
"""Index of the yaw rate, rad/s, in the state vector."""
NAME = "risk_monitor"
"""Registry name of the monitor's run folders."""
SCORES: tuple[str, ...] = ("recon", "latent", "ensemble", "command", "turn")
"""The scores a monitor computes, in report order (the module docstring says each)."""


@dataclass(frozen=True)
class MonitorConfig:
    """The monitor's parts and its alarm."""

    vae: VAEConfig = field(default_factory=VAEConfig)
    """The VAE whose encoder the policy reads and whose decoder scores ``recon``."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """The policy it watches (its ensemble scores ``ensemble``)."""
    reference_size: int = 4096
    """Latents of the policy's training frames kept for ``latent`` (a seeded sample)."""
    knn: int = 5
    """Nearest reference latents averaged by ``latent``."""
    turn_window: int = 30
    """Ticks the ``turn`` score integrates the yaw rate over."""
    tick_s: float = 1.0 / 30.0
    """Control period, s (the ``turn`` score's time step)."""
    score: str = "ensemble"
    """The score that raises the alarm (one of `SCORES`)."""
    threshold: float = math.inf
    """Alarm when the score is at least this (inf: never, an unfitted monitor)."""

    def __post_init__(self) -> None:
        if self.score not in SCORES:
            raise ValueError(f"score must be one of {SCORES}, got {self.score!r}")
        if self.reference_size < 1 or not 1 <= self.knn <= self.reference_size:
            raise ValueError(f"need 1 <= knn <= reference_size, got {self.knn}, {self.reference_size}")
        if self.policy.latent_dim != self.vae.latent_dim:
            raise ValueError(f"policy.latent_dim ({self.policy.latent_dim}) must equal "
                             f"vae.latent_dim ({self.vae.latent_dim})")
        if self.policy.history > 1:
            raise ValueError(f"the risk monitor reads one frame a tick; a policy with a memory "
                             f"(history {self.policy.history}) has no per-frame command to score")
        if self.turn_window < 1 or not self.tick_s > 0:
            raise ValueError(f"need turn_window >= 1 and tick_s > 0, got {self.turn_window}, {self.tick_s}")
        if math.isnan(self.threshold):
            raise ValueError("threshold must be a number, got NaN")


class RiskMonitor(nn.Module):
    """Frame + state → a risk score per tick (`SCORES`), and an alarm."""

    def __init__(self, cfg: MonitorConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or MonitorConfig()
        self.vae = VAE(self.cfg.vae)
        self.policy = LatentPolicy(self.cfg.policy)
        self.register_buffer("reference", torch.zeros(self.cfg.reference_size, self.cfg.vae.latent_dim))
        self._yaw_rates: deque[float] = deque(maxlen=self.cfg.turn_window)
        self.eval()

    @classmethod
    def from_parts(cls, vae: VAE, policy: LatentPolicy, reference: torch.Tensor,
                   knn: int = 5) -> RiskMonitor:
        """A monitor holding copies of ``vae`` and ``policy`` and the (R, L) ``reference``
        latents; unfitted alarm (score ``ensemble``, threshold inf)."""
        cfg = MonitorConfig(vae.cfg, policy.cfg, reference_size=int(reference.shape[0]),
                            knn=min(knn, int(reference.shape[0])))
        mon = cls(cfg)
        mon.vae.load_state_dict(vae.state_dict())
        mon.policy.load_state_dict(policy.state_dict())
        mon.reference.copy_(reference)
        return mon.eval()

    def with_alarm(self, score: str, threshold: float) -> RiskMonitor:
        """This monitor alarming on ``score`` at ``threshold`` (a new config, same weights)."""
        self.cfg = dataclasses.replace(self.cfg, score=score, threshold=float(threshold))
        return self

    @property
    def device(self) -> torch.device:
        """Where the weights are."""
        return self.reference.device

    def reset(self) -> None:
        """A new flight: forget the yaw rates of the last one."""
        self._yaw_rates = deque(maxlen=self.cfg.turn_window)

    @torch.inference_mode()
    def scores(self, images: torch.Tensor, states: torch.Tensor,
               names: Sequence[str] = SCORES) -> dict[str, torch.Tensor]:
        """images: (B, 3, S, S) in [-1, 1] at the VAE's size, states: (B, 6) raw, B consecutive
        ticks of one flight → ``{score: (B,)}`` for each of ``names`` (default every score in
        `SCORES`; ``turn`` over these ticks alone: `turn_scores` takes a whole flight). Only
        what ``names`` needs is computed: the decoder for ``recon`` alone."""
        unknown = set(names) - set(SCORES)
        if unknown:
            raise ValueError(f"unknown scores {sorted(unknown)}; expected some of {SCORES}")
        out: dict[str, torch.Tensor] = {}
        mu, _ = self.vae.encode(images)  # (B, L)
        if "recon" in names:
            out["recon"] = ((self.vae.decode(mu) - images) ** 2).flatten(1).mean(1)  # (B,)
        if "latent" in names:
            dist = torch.cdist(mu, self.reference)  # (B, R)
            out["latent"] = dist.topk(self.cfg.knn, dim=1, largest=False).values.mean(1)  # (B,)
        if "ensemble" in names or "command" in names:
            members = self.policy.member_commands(mu, states)  # (K, B)
            out["command"] = members.mean(0).abs()
            out["ensemble"] = (members.std(0, unbiased=False) if members.shape[0] > 1
                               else torch.zeros_like(out["command"]))
        if "turn" in names:
            out["turn"] = torch.from_numpy(turn_scores(states[:, YAW_RATE].double().cpu().numpy(),
                                                       self.cfg.turn_window, self.cfg.tick_s)).to(mu)
        return {name: out[name] for name in names}

    def preprocess(self, image: np.ndarray) -> torch.Tensor:
        """uint8 (H, W, 3) frame, any size → (1, 3, S, S) in [-1, 1] (`frame_to_model`)."""
        return frame_to_model(image, self.cfg.vae.image_size, self.device)

    def score(self, obs: Mapping[str, np.ndarray]) -> float:
        """This tick's alarm score (``cfg.score``) for an observation (``image``, ``state``),
        one tick after the other of a flight (`reset` between flights)."""
        state = np.array(obs[OBS_STATE], dtype=np.float32).reshape(-1)
        self._yaw_rates.append(float(state[YAW_RATE]))
        if self.cfg.score == "turn":  # the gyro alone: no frame to encode
            return abs(sum(self._yaw_rates)) * self.cfg.tick_s
        image = self.preprocess(np.asarray(obs[OBS_IMAGE]))
        got = self.scores(image, torch.as_tensor(state, device=self.device).reshape(1, -1), (self.cfg.score,))
        return float(got[self.cfg.score][0])

    def alarm(self, score: float) -> bool:
        """Whether ``score`` raises the alarm."""
        return score >= self.cfg.threshold


def turn_scores(yaw_rates: np.ndarray, window: int, tick_s: float) -> np.ndarray:
    """(N,) |Σ yaw rate · tick_s| over each tick's last ``window`` ticks (fewer at the start),
    rad, from (N,) yaw rates, rad/s, of consecutive ticks."""
    c = np.concatenate([[0.0], np.cumsum(np.asarray(yaw_rates, dtype=np.float64))])
    idx = np.arange(1, len(c))
    return np.abs(c[idx] - c[np.maximum(idx - window, 0)]) * tick_s


def save_monitor(monitor: RiskMonitor, run_dir: str | Path, extra: dict[str, Any] | None = None,
                 train: dict[str, Any] | None = None) -> Path:
    """Write ``monitor`` as a run folder (`checkpoint.save_component`); ``extra``: what it was
    fitted from (runs, episodes), ``train``: its settings."""
    return save_component(monitor, run_dir, NAME, extra, train)


def load_monitor(run_dir: str | Path, device: str = "cpu") -> RiskMonitor:
    """The monitor of a ``orchardnav monitor fit`` run folder, in eval mode on ``device``."""
    monitor = load_component(run_dir, NAME, MonitorConfig, RiskMonitor, device)
    monitor.reset()
    return monitor
