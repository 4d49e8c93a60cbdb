"""baseline1: the Ross et al. (2013) features on synthetic images, the ridge fit, the controller."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import ndimage

from orchardnav.controller import Controller
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.models import features as F
from orchardnav.models.ross2013 import (
    Ross2013Config,
    Ross2013Controller,
    Ross2013Model,
    fit_ridge,
)

CFG = F.Ross2013FeatureConfig(flow=True)
"""With the optical flow (off by default), so that its tests see it."""


def _vertical_edge(col: int = 80) -> np.ndarray:
    img = np.zeros((128, 128, 3), np.uint8)
    img[:, col:] = 255
    return img


def _texture(seed: int = 0, size: int = 128) -> np.ndarray:
    tex = ndimage.gaussian_filter(np.random.default_rng(seed).random((size, size)), 2.5)
    return ((tex - tex.min()) / (tex.max() - tex.min())).astype(np.float32)


def _edge_maps(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gx, gy = F.gradients(F.to_gray(img))
    return gx, gy, np.sqrt(gx * gx + gy * gy)


def test_windows_are_row_major_blocks() -> None:
    img = np.arange(8 * 12, dtype=float).reshape(8, 12)
    w = F.windows(img, (2, 3))
    assert w.shape == (6, 4, 4)
    np.testing.assert_array_equal(w[4], img[4:8, 4:8])  # row 1, col 1


def test_vertical_edge_peaks_at_radon_angle_zero() -> None:
    *_, edge = _edge_maps(_vertical_edge(80))  # the edge crosses windows in grid column 2
    radon = F.radon_features(edge, CFG.grid, CFG.radon_angles, CFG.radon_peaks)
    assert radon.shape == (16, 15, 2)
    strongest = radon[:, :, 0]  # (windows, angles)
    for win in (2, 6, 10, 14):
        assert strongest[win].argmax() == 0
        assert strongest[win, 0] == pytest.approx(1.0, abs=1e-5)  # a full line of step 1
    assert np.all(radon[:, :, 0] >= radon[:, :, 1])  # strongest first
    assert np.allclose(strongest[[0, 1, 3]], 0.0)  # no edge, no lines


def test_horizontal_edge_peaks_near_radon_angle_half_pi() -> None:
    img = np.transpose(_vertical_edge(80), (1, 0, 2)).copy()
    *_, edge = _edge_maps(img)
    radon = F.radon_features(edge, CFG.grid, CFG.radon_angles, CFG.radon_peaks)
    best = F.radon_angles(CFG.radon_angles)[radon[8, :, 0].argmax()]
    assert abs(best - math.pi / 2) <= math.pi / CFG.radon_angles  # 84° or 96° of 15 angles


def test_vertical_edge_orientation_histogram_peaks_at_zero() -> None:
    gx, gy, _ = _edge_maps(_vertical_edge(80))
    hist = F.orientation_histogram(gx, gy, CFG.grid, 15, CFG.tensor_sigma)
    assert hist.shape == (16, 15)
    assert hist[6].argmax() == 7  # bin 7 of 15 is centred on orientation 0
    assert hist[6, 7] > 0.99 * hist[6].sum()
    assert np.allclose(hist[0], 0.0)
    gx, gy, _ = _edge_maps(np.transpose(_vertical_edge(80), (1, 0, 2)).copy())
    hist = F.orientation_histogram(gx, gy, CFG.grid, 15, CFG.tensor_sigma)
    assert hist[8].argmax() == 0  # ±π/2, a horizontal edge


def test_laws_masks_on_flat_and_striped_images() -> None:
    flat = np.full((128, 128, 3), 128, np.uint8)
    laws = F.laws_features(F.rgb_to_ycrcb(flat), CFG.grid)
    assert laws.shape == (16, len(F.LAWS_MASKS))
    np.testing.assert_allclose(laws[:, 0], 128 / 255, atol=1e-5)  # Y L5L5: brightness
    np.testing.assert_allclose(laws[:, 1:], 0.0, atol=1e-6)  # no texture, no colour
    stripes = np.zeros((128, 128, 3), np.uint8)
    stripes[:, ::4] = 255  # vertical stripes: horizontal variation only
    laws = F.laws_features(F.rgb_to_ycrcb(stripes), CFG.grid)
    le, el = F.LAWS_MASKS.index(("Y", "L5", "E5")), F.LAWS_MASKS.index(("Y", "E5", "L5"))
    assert laws[:, le].min() > 0.05 and laws[:, el].max() < 1e-6


@pytest.mark.parametrize("shift", [(2.0, 0.0), (0.0, -1.5), (3.0, 2.0)])
def test_shifted_image_gives_its_shift_as_flow(shift: tuple[float, float]) -> None:
    prev = _texture()
    # content moves by (dx, dy)
    curr = ndimage.shift(prev, (shift[1], shift[0]), mode="wrap", order=3)
    flow = F.optical_flow(prev, curr, levels=2, iterations=2, sigma=2.0)
    assert flow.shape == (2, 128, 128)
    inner = flow[:, 16:-16, 16:-16].reshape(2, -1).mean(axis=1)
    np.testing.assert_allclose(inner, shift, atol=0.1)


def test_frame_flow_features_match_the_shift_in_full_frame_pixels() -> None:
    tex = (_texture(1) * 255).astype(np.uint8)
    prev = np.repeat(tex[..., None], 3, axis=2)
    curr = np.roll(prev, 2, axis=1)  # 2 px to the right
    feats = F.frame_features(curr, prev, CFG).reshape(CFG.n_windows, CFG.per_window)
    flow = feats[:, -len(F.FLOW_STATS) :]
    inner = [5, 6, 9, 10]  # the four central windows
    np.testing.assert_allclose(flow[inner, 1], 2.0, atol=0.25)  # mean x
    np.testing.assert_allclose(flow[inner, 2], 0.0, atol=0.25)  # mean y
    first = F.frame_features(curr, None, CFG).reshape(CFG.n_windows, CFG.per_window)
    assert np.all(first[:, -len(F.FLOW_STATS) :] == 0.0)
    np.testing.assert_allclose(first[:, : -len(F.FLOW_STATS)], feats[:, : -len(F.FLOW_STATS)])


def test_frame_features_size_and_bad_frames() -> None:
    img = (np.random.default_rng(0).random((128, 128, 3)) * 255).astype(np.uint8)
    feats = F.frame_features(img, img, CFG)
    assert feats.shape == (CFG.dim,) == (16 * 58,)
    assert feats.dtype == np.float32 and np.all(np.isfinite(feats))
    with pytest.raises(OrchardNavError, match="128, 128, 3"):
        F.frame_features(img[:100], None, CFG)
    with pytest.raises(OrchardNavError, match="uint8"):
        F.frame_features(img.astype(np.float32), None, CFG)


def test_default_features_leave_out_the_flow() -> None:
    cfg = F.Ross2013FeatureConfig()
    assert not cfg.flow and cfg.groups == (F.RADON, F.TENSOR, F.LAWS)
    assert cfg.dim == 16 * 53 and CFG.dim == 16 * 58
    tex = (_texture(1) * 255).astype(np.uint8)
    prev = np.repeat(tex[..., None], 3, axis=2)
    curr = np.roll(prev, 2, axis=1)
    feats = F.frame_features(curr, prev, cfg)
    np.testing.assert_array_equal(feats, F.frame_features(curr, None, cfg))  # no flow: no use
    with_flow = F.frame_features(curr, prev, CFG).reshape(16, -1)[:, : -len(F.FLOW_STATS)]
    np.testing.assert_allclose(feats, with_flow.ravel())  # the same blocks, flow left out


def test_feature_config_is_validated() -> None:
    with pytest.raises(ValueError, match="divide"):
        F.Ross2013FeatureConfig(grid=(3, 4))
    with pytest.raises(ValueError, match="orientation_bins"):
        F.Ross2013FeatureConfig(orientation_bins=1)
    with pytest.raises(ValueError, match="flow levels"):
        F.Ross2013FeatureConfig(flow_levels=6)


def test_sequence_features_reset_flow_at_episode_starts() -> None:
    rng = np.random.default_rng(2)
    frames = (rng.random((4, 128, 128, 3)) * 255).astype(np.uint8)
    episodes = np.array([0, 0, 1, 1])
    feats = F.sequence_features(frames, episodes, CFG).reshape(4, CFG.n_windows, -1)
    nf = len(F.FLOW_STATS)
    assert np.all(feats[[0, 2], :, -nf:] == 0.0) and np.any(feats[[1, 3], :, -nf:] != 0.0)
    np.testing.assert_allclose(feats[3].ravel(), F.frame_features(frames[3], frames[2], CFG))
    mirrored = F.sequence_features(frames, episodes, CFG, mirror=True)
    flipped = np.ascontiguousarray(frames[1, :, ::-1])
    prev = np.ascontiguousarray(frames[0, :, ::-1])
    np.testing.assert_allclose(mirrored[1], F.frame_features(flipped, prev, CFG))


def test_fit_ridge_recovers_a_linear_map_and_picks_alpha_by_cv() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(size=(240, 12)) * rng.uniform(0.1, 10.0, size=12)  # unequal scales
    w = rng.normal(size=12) / x.std(axis=0)
    y = x @ w * 0.1 + 0.05 + rng.normal(scale=0.01, size=240)
    fit = fit_ridge(x, y, groups=np.repeat(np.arange(6), 40), alphas=(1e-3, 1.0, 1e4), folds=3)
    assert fit.alpha in (1e-3, 1.0) and fit.cv_mse[1e4] > fit.cv_mse[fit.alpha]
    pred = (x - fit.mean) / fit.scale @ fit.coef + fit.intercept
    assert np.sqrt(np.mean((pred - y) ** 2)) < 0.02
    with pytest.raises(ValueError, match="alphas"):
        fit_ridge(x, y, alphas=(0.0,))


def test_fit_ridge_goes_on_past_a_best_alpha_at_the_top_of_its_grid() -> None:
    rng = np.random.default_rng(7)
    x = rng.normal(size=(240, 20))
    y = rng.normal(scale=0.3, size=240)  # no signal: the more shrinkage the better
    fit = fit_ridge(x, y, groups=np.repeat(np.arange(6), 40), alphas=(0.1, 1.0), folds=3)
    assert fit.alpha > 1.0 and len(fit.cv_mse) > 2
    assert fit.cv_mse[fit.alpha] == min(fit.cv_mse.values()) < fit.cv_mse[1.0]


def _fitted_model(seed: int = 5) -> Ross2013Model:
    cfg = Ross2013Config(F.Ross2013FeatureConfig(grid=(2, 2), flow=True))
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(40, cfg.features.dim))
    y = np.tanh(x[:, 0])
    model = Ross2013Model(cfg)
    model.set_fit(fit_ridge(x, y, alphas=(1.0, 10.0), folds=2))
    return model


def test_model_forward_equals_numpy_predict_and_survives_a_state_dict() -> None:
    model = _fitted_model()
    x = np.random.default_rng(6).normal(size=(3, model.cfg.features.dim))
    np.testing.assert_allclose(
        model(torch.from_numpy(x)).numpy(), model.predict(x), rtol=1e-9, atol=1e-9
    )
    copy = Ross2013Model(model.cfg)
    copy.load_state_dict(model.state_dict())
    np.testing.assert_allclose(copy.predict(x), model.predict(x))


def test_controller_keeps_the_previous_frame_until_reset() -> None:
    ctrl = Ross2013Controller(_fitted_model())
    assert isinstance(ctrl, Controller)
    rng = np.random.default_rng(7)
    frames = [(rng.random((96, 160, 3)) * 255).astype(np.uint8) for _ in range(3)]  # any size
    state = np.zeros(STATE_DIM, np.float32)
    first = [ctrl.select_action({OBS_IMAGE: f, OBS_STATE: state}) for f in frames]
    assert all(-1.0 <= a <= 1.0 for a in first)
    nf = len(F.FLOW_STATS)
    ctrl.reset()
    feats0 = ctrl.features({OBS_IMAGE: frames[0], OBS_STATE: state}).reshape(4, -1)
    assert np.all(feats0[:, -nf:] == 0.0)  # no previous frame after reset
    feats1 = ctrl.features({OBS_IMAGE: frames[1], OBS_STATE: state}).reshape(4, -1)
    assert np.any(feats1[:, -nf:] != 0.0)
    ctrl.reset()
    again = [ctrl.select_action({OBS_IMAGE: f, OBS_STATE: state}) for f in frames]
    assert again == first
