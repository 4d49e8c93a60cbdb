"""Helpers for the training tests: a tiny recorded flight dataset and tiny configs.

Frames show a bright vertical bar on a dark background; the pilot's command steers away from
it (bar left of centre → turn right, negative), so a policy that reads the image can fit it.
"""

from __future__ import annotations

import numpy as np
import torch

from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.keys import AGENT, PILOT, STATE_DIM
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.vae import VAEConfig
from orchardnav.tick import Tick
from orchardnav.train.policy import PolicyTrainConfig
from orchardnav.train.trainer import TrainerConfig
from orchardnav.train.vae import VAETrainConfig

torch.set_num_threads(1)

H, W = 48, 64
TINY_VAE = VAEConfig(image_size=32, latent_dim=8, channels=(4, 8, 8, 8, 8))


def bar_frame(pos: float, rng: np.random.Generator) -> np.ndarray:
    """uint8 (H, W, 3): noise plus a bright bar centred at ``pos`` ∈ [0, 1] of the width."""
    img = rng.integers(0, 40, (H, W, 3), dtype=np.uint8)
    c = int(round(pos * (W - 1)))
    img[:, max(0, c - 4) : c + 4] = 230
    return img


def record(path, episodes: int = 4, ticks: int = 16, seed: int = 0) -> None:
    """Episodes alternate iteration 0 / 1; every 4th tick is flown by the agent."""
    rng = np.random.default_rng(seed)
    with Recorder(path, codec="png") as rec:
        for e in range(episodes):
            it = e % 2
            rec.begin_episode(EpisodeMeta(source="sim", controller="expert", iteration=it, seed=e))
            for t in range(ticks):
                pos = rng.uniform(0.1, 0.9)
                cmd = float(np.clip(2.0 * (pos - 0.5) * -1.0, -1, 1))
                state = rng.normal(0, 0.1, STATE_DIM).astype(np.float32)
                state[5] = 1.8
                who = AGENT if t % 4 == 3 else PILOT
                rec.append(Tick(timestamp=t / 30, image=bar_frame(pos, rng), state=state,
                                command=cmd, controlled_by=who, pilot_command=cmd,
                                iteration=it))
            rec.end_episode()


def fast_trainer(**kw) -> TrainerConfig:
    base = dict(epochs=2, batch_size=8, lr=1e-3, device="cpu", progress=False, patience=0,
                val_fraction=0.25)
    base.update(kw)
    return TrainerConfig(**base)


def tiny_vae_cfg(**kw) -> VAETrainConfig:
    return VAETrainConfig(model=TINY_VAE, trainer=fast_trainer(**kw), recon_grid=4)


def tiny_policy_cfg(**kw) -> PolicyTrainConfig:
    extra = {k: kw.pop(k) for k in list(kw) if k in ("precompute_latents", "sample_latent",
                                                     "shuffle_commands", "controlled_by")}
    return PolicyTrainConfig(model=PolicyConfig(hidden=(32, 32)), trainer=fast_trainer(**kw),
                             **extra)




def fly_training_rows_alone(env, agent, profile, seeds) -> np.ndarray:
    """Distance flown alone (m) on each of the profile's training rows, in the season, time of
    day and weather it was demonstrated in (new gusts and imbalance: ``seeds``, one a flight)."""
    from orchardnav.eval.rollout import fly_alone
    from orchardnav.imitation.plan import flight_specs

    demos = flight_specs(profile, 0, None)
    out = []
    for i, seed in enumerate(seeds):
        demo = demos[i % len(demos)]
        out.append(fly_alone(env, agent, seed, demo.reset_options()).distance)
    return np.array(out)
