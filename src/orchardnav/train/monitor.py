"""Fit a `RiskMonitor` to a VAE-controller run: its VAE, its policy, and the latents of the
frames the policy was fitted on (the ``latent`` score's reference).

Which score raises the alarm, and at what threshold, is chosen on recorded flights by
`orchardnav.eval.monitor`; a monitor fitted here alone never alarms (threshold inf).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from orchardnav.data.torch import Demonstrations
from orchardnav.errors import OrchardNavError
from orchardnav.keys import PILOT
from orchardnav.models.checkpoint import read_provenance, read_run_config
from orchardnav.models.monitor import RiskMonitor
from orchardnav.models.registry import load_model
from orchardnav.models.vae import VAE, to_model_range
from orchardnav.models.vae_controller import load_vae_controller
from orchardnav.paths import resolved_path
from orchardnav.train.common import open_dataset

log = logging.getLogger(__name__)

ENCODE_BATCH = 256
"""Frames encoded at once."""


def monitor_parts(policy_run: str | Path) -> tuple[Path, Path]:
    """(the VAE run, the dataset) a ``train policy`` run was fitted from, absolute."""
    policy_run = Path(policy_run)
    cfg = read_run_config(policy_run, model="vae_controller")
    stored = cfg.extra.get("vae_run")
    if not stored:
        raise OrchardNavError(f"{policy_run}: the run does not name its VAE run (config extra.vae_run)")
    vae_run = resolved_path(stored, policy_run)
    prov = read_provenance(policy_run)
    if not prov.dataset:
        raise OrchardNavError(f"{policy_run}: the run does not name its dataset (provenance.yaml)")
    return vae_run, Path(prov.dataset)


@torch.inference_mode()
def fit_monitor(policy_run: str | Path, reference_size: int = 4096, knn: int = 5,
                seed: int = 0, progress: bool = False) -> RiskMonitor:
    """The monitor of ``policy_run``: its VAE (for ``recon``), its policy (``ensemble``,
    ``command``) and ``reference_size`` latents μ, a seeded sample of the pilot's frames the
    policy was fitted on (``latent``).

    Args:
        policy_run: a ``train policy`` run folder (the imitation loop's ``iter_K/policy``).
        reference_size: reference latents kept (fewer if the policy saw fewer frames).
        knn: nearest reference latents the ``latent`` score averages.
        seed: seeds the sample.
        progress: show a progress bar while the frame cache fills.
    """
    vae_run, dataset = monitor_parts(policy_run)
    vae: VAE = load_model(vae_run, model="vae")
    policy = load_vae_controller(policy_run).policy
    prov = read_provenance(policy_run)
    ds = open_dataset(dataset)
    demos = Demonstrations(ds, list(prov.train_episodes), size=vae.cfg.image_size,
                           controlled_by=PILOT, max_iteration=prov.max_iteration, progress=progress)
    if len(demos) == 0:
        raise OrchardNavError(f"{policy_run}: its training episodes hold no pilot frames")
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(demos), size=min(reference_size, len(demos)), replace=False))
    latents = []
    for start in range(0, len(pick), ENCODE_BATCH):
        frames = torch.stack([demos[int(i)].image for i in pick[start:start + ENCODE_BATCH]])
        latents.append(vae.encode(to_model_range(frames))[0])  # (B, L) μ
    reference = torch.cat(latents)
    log.info("monitor: %d reference latents from %d pilot frames", len(reference), len(demos))
    return RiskMonitor.from_parts(vae, policy, reference, knn=knn)
