import dataclasses
import math

import numpy as np
import pytest
import torch

from orchardnav.keys import OBS_IMAGE, OBS_STATE
from orchardnav.models.monitor import SCORES, MonitorConfig, RiskMonitor, load_monitor, save_monitor
from orchardnav.models.policy import LatentPolicy, PolicyConfig
from orchardnav.models.vae import VAE, VAEConfig, to_model_range

VAE_CFG = VAEConfig(image_size=32, latent_dim=8, channels=(4, 8, 8, 8, 8))


def _monitor(ensemble=3, reference=None):
    torch.manual_seed(0)
    vae = VAE(VAE_CFG).eval()
    policy = LatentPolicy(PolicyConfig(latent_dim=8, hidden=(16,), ensemble=ensemble)).eval()
    ref = torch.randn(20, 8) if reference is None else reference
    return RiskMonitor.from_parts(vae, policy, ref, knn=3), vae, policy


def _batch(n=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (n, 3, 32, 32), generator=g, dtype=torch.uint8)
    return to_model_range(images), torch.randn(n, 6, generator=g)


def test_each_score_is_what_its_name_says():
    mon, vae, policy = _monitor()
    x, s = _batch()
    got = mon.scores(x, s)
    assert set(SCORES) <= set(got) and all(got[k].shape == (5,) for k in SCORES)
    with torch.no_grad():
        mu, _ = vae.encode(x)
        recon = ((vae.decode(mu) - x) ** 2).mean(dim=(1, 2, 3))
        knn = torch.cdist(mu, mon.reference).sort(dim=1).values[:, :3].mean(1)
        members = policy.member_commands(mu, s)
    torch.testing.assert_close(got["recon"], recon)
    torch.testing.assert_close(got["latent"], knn)
    torch.testing.assert_close(got["ensemble"], members.std(0, unbiased=False))
    torch.testing.assert_close(got["command"], members.mean(0).abs())


def test_a_latent_in_the_reference_is_at_distance_zero_and_one_member_never_disagrees():
    x, s = _batch(3)
    vae = VAE(VAE_CFG).eval()
    with torch.no_grad():
        mu, _ = vae.encode(x)
    mon = RiskMonitor.from_parts(vae, LatentPolicy(PolicyConfig(latent_dim=8, hidden=(16,))), mu, knn=1)
    got = mon.scores(x, s)
    assert torch.allclose(got["latent"], torch.zeros(3), atol=1e-3)
    assert torch.equal(got["ensemble"], torch.zeros(3))


def test_an_unfitted_monitor_never_alarms_and_a_fitted_one_does_above_its_threshold():
    mon, _, _ = _monitor()
    obs = {OBS_IMAGE: np.zeros((48, 64, 3), np.uint8), OBS_STATE: np.zeros(6, np.float32)}
    score = mon.score(obs)
    assert math.isfinite(score) and not mon.alarm(score)
    mon.with_alarm("recon", score)
    assert mon.alarm(mon.score(obs)) and not mon.alarm(score - 1e-3)
    with pytest.raises(ValueError, match="expected an"):
        mon.score({OBS_IMAGE: np.zeros((48, 64), np.uint8), OBS_STATE: np.zeros(6, np.float32)})


def test_a_saved_monitor_loads_with_its_weights_reference_and_alarm(tmp_path):
    mon, _, _ = _monitor()
    mon.with_alarm("latent", 1.25)
    save_monitor(mon, tmp_path / "m", extra={"policy_run": "p"})
    back = load_monitor(tmp_path / "m")
    assert back.cfg == mon.cfg and back.cfg.score == "latent" and back.cfg.threshold == 1.25
    x, s = _batch()
    for k in SCORES:
        torch.testing.assert_close(back.scores(x, s)[k], mon.scores(x, s)[k])


def test_the_config_refuses_what_cannot_work():
    with pytest.raises(ValueError, match="score must be"):
        MonitorConfig(score="guess")
    with pytest.raises(ValueError, match="knn"):
        MonitorConfig(reference_size=3, knn=4)
    with pytest.raises(ValueError, match="latent_dim"):
        MonitorConfig(vae=VAE_CFG)  # the policy's latent is the paper's 256
    with pytest.raises(ValueError, match="NaN"):
        MonitorConfig(threshold=float("nan"))


def test_a_broken_monitor_file_is_one_clear_error(tmp_path):
    from orchardnav.errors import OrchardNavError

    mon, _, _ = _monitor()
    save_monitor(mon, tmp_path / "m")
    (tmp_path / "m" / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(OrchardNavError, match="model.safetensors"):
        load_monitor(tmp_path / "m")
    with pytest.raises(OrchardNavError, match="not found"):
        load_monitor(tmp_path / "nothing")


def test_the_turn_score_is_the_yaw_rate_integrated_over_its_window():
    from orchardnav.models.monitor import turn_scores

    rates = np.array([1.0, 1.0, -1.0, 2.0, 0.0])
    assert turn_scores(rates, window=2, tick_s=0.5).tolist() == [0.5, 1.0, 0.0, 0.5, 1.0]
    mon, _, _ = _monitor()
    mon.with_alarm("turn", 0.0)
    mon.cfg = dataclasses.replace(mon.cfg, turn_window=2, tick_s=0.5)
    mon.reset()
    got = [mon.score({OBS_IMAGE: np.zeros((8, 8, 3), np.uint8), OBS_STATE: np.array([0, 0, 0, 0, r, 1.8])})
           for r in rates]
    assert got == pytest.approx([0.5, 1.0, 0.0, 0.5, 1.0])
    mon.reset()
    assert mon.score({OBS_IMAGE: np.zeros((8, 8, 3), np.uint8), OBS_STATE: np.zeros(6)}) == 0.0


def test_asked_for_some_scores_the_monitor_gives_those_alone_and_the_same_values():
    mon, _, _ = _monitor()
    x, s = _batch()
    every = mon.scores(x, s)
    some = mon.scores(x, s, ("command", "latent"))
    assert list(some) == ["command", "latent"]
    for k in some:
        torch.testing.assert_close(some[k], every[k])
    with pytest.raises(ValueError, match="unknown scores"):
        mon.scores(x, s, ("guess",))
