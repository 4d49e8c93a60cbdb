"""The VAE controller behind the `Controller` protocol."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from orchardnav.controller import Controller
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
from orchardnav.models.policy import LatentPolicy, PolicyConfig
from orchardnav.models.registry import load_controller
from orchardnav.models.vae import VAE, VAEConfig
from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

torch.set_num_threads(1)

SMALL = VAEControllerConfig(
    VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
    PolicyConfig(latent_dim=8, hidden=(16, 16)),
)


def _obs(h: int, w: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        OBS_IMAGE: rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        OBS_STATE: rng.normal(size=STATE_DIM).astype(np.float32),
    }


def test_is_a_controller_and_takes_any_frame_size():
    torch.manual_seed(0)
    ctrl = VAEController(SMALL)
    assert isinstance(ctrl, Controller)
    ctrl.reset()
    for h, w in [(480, 640), (32, 32), (17, 50)]:
        a = ctrl.select_action(_obs(h, w))
        assert isinstance(a, float) and -1.0 <= a <= 1.0


def test_default_sizes_resize_to_128():
    ctrl = VAEController()
    assert ctrl.preprocess(_obs(480, 640)[OBS_IMAGE]).shape == (1, 3, 128, 128)


def test_deterministic_eval_mode_and_no_grad():
    torch.manual_seed(0)
    ctrl = VAEController(SMALL)
    ctrl.train()  # even if someone left it training, it acts in eval mode (BN running stats)
    obs = _obs(60, 80, seed=3)
    a = ctrl.select_action(obs)
    assert not ctrl.training
    assert ctrl.select_action(obs) == a
    image = ctrl.preprocess(obs[OBS_IMAGE])
    state = torch.from_numpy(obs[OBS_STATE])[None]
    with torch.no_grad():
        mu, _ = ctrl.encoder(image)
        want = ctrl.policy(mu, state)
    assert a == pytest.approx(float(want[0]), abs=1e-6)


def test_from_parts_copies_the_encoder_and_policy():
    torch.manual_seed(0)
    vae, policy = VAE(SMALL.vae).eval(), LatentPolicy(SMALL.policy)
    ctrl = VAEController.from_parts(vae, policy)
    x = torch.rand(2, 3, 32, 32) * 2 - 1
    s = torch.randn(2, STATE_DIM)
    with torch.no_grad():
        assert torch.allclose(ctrl(x, s), policy(vae.encode(x)[0], s))


def test_latent_sizes_must_agree():
    with pytest.raises(ValueError, match="latent_dim"):
        VAEControllerConfig(VAEConfig(latent_dim=8), PolicyConfig(latent_dim=16))


def test_load_controller_from_a_run_folder(tmp_path):
    torch.manual_seed(0)
    ctrl = VAEController(SMALL)
    save_weights(ctrl, tmp_path / "model.safetensors", "vae_controller")
    from orchardnav.config import to_dict

    write_run_config(tmp_path, RunConfig("vae_controller", to_dict(SMALL)))
    loaded = load_controller(tmp_path)
    assert isinstance(loaded, VAEController)
    obs = _obs(48, 64)
    assert loaded.select_action(obs) == ctrl.select_action(obs)


def test_resize_matches_the_training_frame_cache():
    from orchardnav.data.cache import resize_frame

    image = _obs(480, 640, seed=5)[OBS_IMAGE]
    ctrl = VAEController()
    want = torch.from_numpy(resize_frame(image, 128)).float() / 255.0 * 2 - 1
    assert torch.equal(ctrl.preprocess(image)[0], want)


MEMORY = VAEControllerConfig(SMALL.vae, PolicyConfig(latent_dim=8, hidden=(16, 16), history=3,
                                                     history_stride=2))


def test_a_memory_policy_reads_the_latents_of_earlier_ticks_newest_first():
    torch.manual_seed(0)
    ctrl = VAEController(MEMORY)
    assert ctrl.has_memory and ctrl.policy.mlp[0].in_features == 3 * 8 + STATE_DIM
    obs = [_obs(32, 32, seed=i) for i in range(6)]
    ctrl.reset()
    flown = [ctrl.select_action(o) for o in obs]
    with torch.no_grad():
        mus = [ctrl.encoder(ctrl.preprocess(o[OBS_IMAGE]))[0] for o in obs]  # (1, L) each
        for t, o in enumerate(obs):
            past = torch.cat([mus[max(t - 2, 0)], mus[max(t - 4, 0)]], dim=-1)  # ticks t-2, t-4
            state = torch.as_tensor(o[OBS_STATE]).reshape(1, -1)
            expected = float(ctrl(ctrl.preprocess(o[OBS_IMAGE]), state, past)[0].clamp(-1, 1))
            assert flown[t] == pytest.approx(expected, abs=1e-6)
    # the first tick's memory is its own frame, and reset forgets the flight
    ctrl.reset()
    fresh = ctrl.select_action(obs[5])
    state5 = torch.as_tensor(obs[5][OBS_STATE]).reshape(1, -1)
    with torch.no_grad():
        assert fresh == pytest.approx(float(ctrl(ctrl.preprocess(obs[5][OBS_IMAGE]), state5)[0]), abs=1e-6)
    assert abs(fresh - flown[5]) > 1e-6  # what it remembered changed its command


def test_a_memory_policy_has_no_onnx_form():
    from orchardnav.errors import OrchardNavError
    from orchardnav.models.onnx_export import export_graph, exportable

    ctrl = VAEController(MEMORY)
    assert not exportable(ctrl) and exportable(VAEController(SMALL))
    with pytest.raises(OrchardNavError, match="memory"):
        export_graph(ctrl)
