"""train_policy on a tiny recorded dataset through a tiny VAE: both paths, filters, resume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from train_helpers import bar_frame, tiny_policy_cfg

from orchardnav.controller import Controller
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE
from orchardnav.models.checkpoint import read_provenance, read_run_config
from orchardnav.models.registry import load_model
from orchardnav.models.vae_controller import VAEController
from orchardnav.train import load_controller, train_policy
from orchardnav.train.policy import PolicyTrainConfig

torch.set_num_threads(1)


def _weights(run):
    return load_model(run).state_dict()


@pytest.fixture(scope="module")
def policy_run(vae_run, tiny_dataset, tmp_path_factory):
    return train_policy(vae_run, tiny_dataset, tmp_path_factory.mktemp("p") / "pol",
                        tiny_policy_cfg(epochs=3))


def test_policy_run_is_a_self_contained_controller(policy_run, vae_run):
    ctrl = load_controller(policy_run)
    assert isinstance(ctrl, VAEController) and isinstance(ctrl, Controller)
    # the encoder is the VAE run's, untouched
    vae = load_model(vae_run, "vae")
    for k, v in vae.encoder.state_dict().items():
        assert torch.equal(ctrl.encoder.state_dict()[k], v), k
    rng = np.random.default_rng(0)
    obs = {OBS_IMAGE: bar_frame(0.3, rng), OBS_STATE: np.zeros(6, np.float32)}
    assert -1.0 <= ctrl.select_action(obs) <= 1.0
    # normalisation statistics are in the checkpoint, taken over mirrored states too
    norm = ctrl.policy.normalizer
    assert abs(float(norm.mean[0])) < 1e-6 and float(norm.mean[5]) == pytest.approx(1.8)
    prov = read_provenance(policy_run)
    assert prov.parent == str(vae_run.resolve())
    # pilot ticks only: 12 of 16 per episode
    assert prov.n_train == 12 * len(prov.train_episodes)
    cfg = read_run_config(policy_run, "vae_controller")
    assert cfg.model_config["policy"]["latent_dim"] == 8  # taken from the VAE


def test_max_iteration_keeps_earlier_demonstrations(vae_run, tiny_dataset, tmp_path):
    out = train_policy(vae_run, tiny_dataset, tmp_path / "p0", tiny_policy_cfg(epochs=1),
                       max_iteration=0)
    prov = read_provenance(out)
    n_iter0 = sum(1 for e in prov.train_episodes if e % 2 == 0)
    assert prov.max_iteration == 0 and prov.n_train == 12 * n_iter0


@pytest.mark.parametrize("precompute", [True, False])
def test_seeded_and_fits_the_training_commands(vae_run, tiny_dataset, tmp_path, precompute):
    # μ of a barely trained 8-d VAE is faint next to σ ≈ 1, so fit on μ here
    cfg = tiny_policy_cfg(epochs=30, val_fraction=0.0, precompute_latents=precompute, lr=1e-2,
                          sample_latent=False)
    a = train_policy(vae_run, tiny_dataset, tmp_path / "a", cfg)
    b = train_policy(vae_run, tiny_dataset, tmp_path / "b", cfg)
    wa, wb = _weights(a), _weights(b)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    import json

    lines = [json.loads(x) for x in (a / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["train_mse"] < 0.6 * lines[0]["train_mse"]


def test_shuffled_commands_give_other_weights(vae_run, tiny_dataset, tmp_path):
    plain = train_policy(vae_run, tiny_dataset, tmp_path / "a", tiny_policy_cfg(epochs=1))
    shuf = train_policy(vae_run, tiny_dataset, tmp_path / "b",
                        tiny_policy_cfg(epochs=1, shuffle_commands=True))
    wa, wb = _weights(plain), _weights(shuf)
    assert not torch.equal(wa["policy.mlp.0.weight"], wb["policy.mlp.0.weight"])


def test_resume_after_a_kill_matches(vae_run, tiny_dataset, tmp_path):
    cfg = tiny_policy_cfg(epochs=3)
    full = train_policy(vae_run, tiny_dataset, tmp_path / "full", cfg)
    short = train_policy(vae_run, tiny_dataset, tmp_path / "k", tiny_policy_cfg(epochs=1))
    # pretend the 3-epoch run was killed after its first epoch: same config on disk, resume
    import yaml

    from orchardnav.config import to_dict
    from orchardnav.models.checkpoint import CONFIG_FILE

    doc = yaml.safe_load((short / CONFIG_FILE).read_text())
    doc["train"]["trainer"] = to_dict(cfg.trainer)
    (short / CONFIG_FILE).write_text(yaml.safe_dump(doc))
    state = torch.load(short / "resume.pt", weights_only=True)
    state["finished"] = False
    torch.save(state, short / "resume.pt")
    train_policy(vae_run, tiny_dataset, short, cfg, resume=True)
    wf, wk = _weights(full), _weights(short)
    assert all(torch.equal(wf[k], wk[k]) for k in wf)


def test_wrong_runs_fail_clearly(vae_run, policy_run, tiny_dataset, tmp_path):
    with pytest.raises(OrchardNavError, match="expected a 'vae' run"):
        train_policy(policy_run, tiny_dataset, tmp_path / "x", tiny_policy_cfg())
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.yaml").write_text((vae_run / "config.yaml").read_text())
    (tmp_path / "broken" / "model.safetensors").write_bytes(b"\x01\x02garbage")
    with pytest.raises(OrchardNavError, match="not a readable safetensors"):
        train_policy(tmp_path / "broken", tiny_dataset, tmp_path / "y", tiny_policy_cfg())
    with pytest.raises(OrchardNavError, match="does not fly"):
        load_controller(vae_run)


def test_no_demonstrations_is_an_error(vae_run, tiny_dataset, tmp_path):
    with pytest.raises(OrchardNavError, match="no agent demonstrations|no .* demonstrations"):
        train_policy(vae_run, tiny_dataset, tmp_path / "p",
                     tiny_policy_cfg(controlled_by="agent"), max_iteration=-1)


def test_config_validation():
    with pytest.raises(ValueError, match="'human'"):
        PolicyTrainConfig(controlled_by="human")
    with pytest.raises(ValueError, match="'steer'"):
        PolicyTrainConfig(label="steer")


def test_shuffled_commands_keep_the_magnitudes_and_lose_the_sign():
    from orchardnav.train.policy import shuffled_commands

    c = torch.linspace(-0.2, 0.8, 2001)  # a biased command distribution
    s = shuffled_commands(c, seed=3)
    torch.testing.assert_close(s.abs().sort().values, c.abs().sort().values)
    assert abs(float(s.mean())) < 0.05 < float(c.mean())  # no sign left for a mirror flip to tie
    assert torch.equal(s, shuffled_commands(c, seed=3))
    assert not torch.equal(s, shuffled_commands(c, seed=4))


def test_an_ensemble_flies_the_mean_of_its_members(vae_run, tiny_dataset, tmp_path):
    from orchardnav.models.policy import PolicyConfig

    cfg = tiny_policy_cfg(epochs=2)
    cfg = dataclasses.replace(cfg, model=PolicyConfig(hidden=(32, 32), ensemble=3))
    ctrl = load_controller(train_policy(vae_run, tiny_dataset, tmp_path / "e", cfg))
    z, state = 0.1 * torch.randn(5, 8), ctrl.policy.normalizer.mean.expand(5, 6).clone()
    members = ctrl.policy.member_commands(z, state)
    assert members.shape == (3, 5)
    assert torch.allclose(ctrl.policy(z, state), members.mean(0))
    assert not torch.allclose(members[0], members[1])  # initialised apart


def test_take_overs_can_weigh_more(vae_run, tiny_dataset, tmp_path, monkeypatch):
    import orchardnav.train.policy as tp

    seen = {}
    real = tp.Trainer

    def spy(task, tcfg, train_set, *a, **k):
        seen["weights"] = train_set.weights.clone()
        return real(task, tcfg, train_set, *a, **k)

    monkeypatch.setattr(tp, "Trainer", spy)
    plain = train_policy(vae_run, tiny_dataset, tmp_path / "a", tiny_policy_cfg(epochs=1))
    assert torch.all(seen["weights"] == 1.0)
    cfg = dataclasses.replace(tiny_policy_cfg(epochs=1), intervention_weight=3.0)
    heavy = train_policy(vae_run, tiny_dataset, tmp_path / "b", cfg)
    # iteration-1 episodes (odd ids) are the take-overs: 12 pilot ticks each
    prov = read_provenance(heavy)
    n_later = 12 * sum(1 for e in prov.train_episodes if e % 2 == 1)
    assert int((seen["weights"] == 3.0).sum()) == n_later > 0
    assert int((seen["weights"] == 1.0).sum()) == prov.n_train - n_later
    wa, wb = _weights(plain), _weights(heavy)
    assert not torch.equal(wa["policy.mlp.0.weight"], wb["policy.mlp.0.weight"])
    with pytest.raises(ValueError, match="intervention_weight"):
        PolicyTrainConfig(intervention_weight=0.0)


def test_a_memory_policy_learns_from_the_frames_before_each_demonstration(vae_run, tiny_dataset, tmp_path,
                                                                          monkeypatch):
    import orchardnav.train.policy as tp
    from orchardnav.data.reader import FlightDataset
    from orchardnav.data.torch import TickFrames
    from orchardnav.models.policy import PolicyConfig
    from orchardnav.models.vae import to_model_range

    seen = {}
    real = tp.Trainer

    def spy(task, tcfg, train_set, *a, **k):
        seen["set"] = train_set
        return real(task, tcfg, train_set, *a, **k)

    monkeypatch.setattr(tp, "Trainer", spy)
    cfg = tiny_policy_cfg(epochs=1, val_fraction=0.0)
    cfg = dataclasses.replace(cfg, model=PolicyConfig(hidden=(32, 32), history=3, history_stride=2))
    ctrl = load_controller(train_policy(vae_run, tiny_dataset, tmp_path / "m", cfg))
    assert ctrl.has_memory and ctrl.cfg.policy.history_offsets == (0, 2, 4)
    latents = seen["set"]
    assert latents.mu.shape == (len(latents), 2, 3 * 8)  # (N, original and mirror, H·L)
    # sample 5 is episode 0's tick 6 (ticks 3, 7, … are the agent's): it remembers ticks 4 and 2
    ds = FlightDataset(tiny_dataset)
    frames = TickFrames(ds, [(0, np.array([6, 4, 2]))], size=ctrl.cfg.vae.image_size)
    with torch.no_grad():
        mu, _ = ctrl.encoder(to_model_range(torch.stack([frames[i] for i in range(3)])))
    assert torch.allclose(latents.mu[5, 0], mu.reshape(-1), atol=1e-5)
    # the first tick remembers itself
    first = latents.mu[0, 0].reshape(3, 8)
    assert torch.allclose(first[1], first[0]) and torch.allclose(first[2], first[0])
    ctrl.reset()
    a = ctrl.select_action({OBS_IMAGE: bar_frame(0.3, np.random.default_rng(0)),
                            OBS_STATE: np.zeros(6, np.float32)})
    assert -1.0 <= a <= 1.0
    with pytest.raises(ValueError, match="precompute_latents"):
        dataclasses.replace(cfg, precompute_latents=False)
