"""train_vae on a tiny recorded dataset: run folder, reconstructions, resume, errors."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from train_helpers import tiny_vae_cfg

from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import read_provenance, read_run_config
from orchardnav.models.registry import load_model
from orchardnav.models.vae import VAE
from orchardnav.train.vae import VAETrainConfig, train_vae

torch.set_num_threads(1)


def test_run_folder_holds_everything(vae_run, tiny_dataset):
    for name in ("config.yaml", "model.safetensors", "provenance.yaml", "resume.pt",
                 "metrics.jsonl"):
        assert (vae_run / name).is_file(), name
    assert sorted(p.name for p in (vae_run / "recon").iterdir()) == [
        "epoch_001.png", "epoch_002.png"
    ]
    assert any((vae_run / "tb").iterdir())
    vae = load_model(vae_run, "vae")
    assert isinstance(vae, VAE) and vae.cfg.image_size == 32
    prov = read_provenance(vae_run)
    assert sorted(prov.train_episodes + prov.val_episodes) == [0, 1, 2, 3]
    assert prov.val_episodes and prov.n_train == 16 * len(prov.train_episodes)
    assert prov.dataset == str(tiny_dataset.resolve())
    cfg = read_run_config(vae_run, "vae")
    assert cfg.train["beta"] == 3.0


def test_paper_size_trains_a_couple_of_steps(tiny_dataset, tmp_path):
    cfg = VAETrainConfig(trainer=tiny_vae_cfg(epochs=1, batch_size=4,
                                              max_steps_per_epoch=2).trainer, recon_grid=2)
    out = train_vae(tiny_dataset, tmp_path / "vae128", cfg, episodes=[0, 1])
    assert load_model(out, "vae").cfg.image_size == 128


def test_same_seed_same_weights_and_resume(tiny_dataset, tmp_path):
    a = train_vae(tiny_dataset, tmp_path / "a", tiny_vae_cfg(epochs=1, max_steps_per_epoch=3))
    b = train_vae(tiny_dataset, tmp_path / "b", tiny_vae_cfg(epochs=1, max_steps_per_epoch=3))
    wa, wb = load_model(a).state_dict(), load_model(b).state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    # refuses to overwrite; resuming a finished run is a no-op; config changes are refused
    with pytest.raises(OrchardNavError, match="already holds a run"):
        train_vae(tiny_dataset, a, tiny_vae_cfg(epochs=1, max_steps_per_epoch=3))
    train_vae(tiny_dataset, a, tiny_vae_cfg(epochs=1, max_steps_per_epoch=3), resume=True)
    with pytest.raises(OrchardNavError, match="another config"):
        train_vae(tiny_dataset, a, tiny_vae_cfg(epochs=1, lr=1.0), resume=True)
    with pytest.raises(OrchardNavError, match="nothing to resume"):
        train_vae(tiny_dataset, tmp_path / "c", tiny_vae_cfg(), resume=True)


def test_config_validation():
    with pytest.raises(ValueError, match="-1"):
        VAETrainConfig(beta=-1.0)


def test_a_fine_tune_starts_from_the_given_vae(vae_run, tiny_dataset, tmp_path):
    cfg = tiny_vae_cfg(epochs=1, lr=1e-9)  # a step too small to move: the start shows
    tuned = train_vae(tiny_dataset, tmp_path / "ft", cfg, init_from=vae_run)
    fresh = train_vae(tiny_dataset, tmp_path / "fresh", cfg)
    start, a, b = (load_model(r, "vae").state_dict() for r in (vae_run, tuned, fresh))
    key = "encoder.conv.0.weight" if "encoder.conv.0.weight" in start else next(iter(start))
    assert torch.allclose(a[key], start[key], atol=1e-6)
    assert not torch.allclose(b[key], start[key], atol=1e-6)
    assert read_provenance(tuned).parent == str(vae_run.resolve())
    other = tiny_vae_cfg(epochs=1)
    other = dataclasses.replace(other, model=dataclasses.replace(other.model, latent_dim=4))
    with pytest.raises(OrchardNavError, match="other sizes"):
        train_vae(tiny_dataset, tmp_path / "bad", other, init_from=vae_run)
