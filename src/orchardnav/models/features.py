"""Hand-made visual features of Ross et al. (2013), as pure numpy/scipy functions.

baseline1 describes each camera frame by statistics over a coarse grid of windows:

============================  ===============================================  ==========
feature group                 per window                                       count
============================  ===============================================  ==========
Radon transform               the 2 strongest line integrals of the edge map,  15 × 2
                              at each of 15 angles
structure-tensor orientation  histogram of the dominant gradient orientation,  15
                              weighted by the tensor's anisotropy
Laws' texture masks           mean (absolute) response of 6 masks on Y and     8
                              the L5L5 mask on Cr and Cb
optical flow (``flow=True``)  max magnitude, mean x, mean y, std x, std y      5
============================  ===============================================  ==========

With the default 4 × 4 grid of 32 × 32 windows on the 128 × 128 frame that is
16 × 53 = 848 features, or 16 × 58 = 928 with the optical flow, which is off by default
(`Ross2013FeatureConfig.flow` says why: it measures the drone's own turn). Image coordinates
throughout: x to the right (columns), y down (rows), pixels. Angles are in radians inside;
the Radon angle θ is the direction of the projection axis ``s = x cos θ + y sin θ``, so a
vertical line (x = const) peaks at θ = 0 and a horizontal one at θ = π/2. The
structure-tensor orientation is the dominant *gradient* direction in (-π/2, π/2]: a vertical
edge (a horizontal gradient) has orientation 0.

Everything is vectorised over the windows, because the controller runs it every tick of the
30 Hz loop (its speed per frame is measured in ``docs/baselines.md``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse

from orchardnav.errors import OrchardNavError

RADON = "radon"
TENSOR = "tensor"
LAWS = "laws"
FLOW = "flow"
GROUPS: tuple[str, ...] = (RADON, TENSOR, LAWS, FLOW)
"""Feature groups, in the order they appear within a window's block."""

_L5 = np.array([1.0, 4.0, 6.0, 4.0, 1.0]) / 16.0
_E5 = np.array([-1.0, -2.0, 0.0, 2.0, 1.0]) / 6.0
_S5 = np.array([-1.0, 0.0, 2.0, 0.0, -1.0]) / 4.0
_LAWS_1D = {"L5": _L5, "E5": _E5, "S5": _S5}

LAWS_MASKS: tuple[tuple[str, str, str], ...] = (
    ("Y", "L5", "L5"),
    ("Y", "L5", "E5"),
    ("Y", "E5", "L5"),
    ("Y", "E5", "E5"),
    ("Y", "S5", "S5"),
    ("Y", "L5", "S5"),
    ("Cr", "L5", "L5"),
    ("Cb", "L5", "L5"),
)
"""Laws' masks as (channel, vertical kernel, horizontal kernel): ``("Y", "L5", "E5")`` smooths
down the columns and differentiates along the rows, i.e. responds to vertical edges. L5L5 is a
local mean (kept signed: brightness, chroma); the others are texture energies (mean |response|).
"""

FLOW_STATS: tuple[str, ...] = ("max_mag", "mean_x", "mean_y", "std_x", "std_y")
"""Optical-flow statistics per window, px/frame of the ``image_size`` frame."""


@dataclass(frozen=True)
class Ross2013FeatureConfig:
    """How the Ross et al. (2013) features are computed.

    The optical flow is off by default because it lets the regression copy its own turn instead
    of reading the row. Between two frames the drone's yaw rate ω shifts the whole image
    sideways by about f·ω·dt px, so on the pilot's demonstrations the flow measures the current
    yaw rate, and the yaw rate is the last command, lagged by the rate loop and smoothed by the
    pilot's sticks. Taking the rigid rotation out of the flow does not remove the shortcut: the
    flow of textureless and edge-only regions depends on the rotation in ways a rigid-rotation
    model does not undo. The measurements behind this (how well the flow predicts the command
    and the yaw rate, and how far the regression flew with and without it) are in
    ``docs/baselines.md`` ("ross2013: features + ridge" and "Closed-loop check").
    """

    image_size: int = 128
    """Side of the square RGB frame the features read, px (the dataset's training size)."""
    grid: tuple[int, int] = (4, 4)
    """Windows as (rows, columns); each must divide ``image_size``."""
    radon_angles: int = 15
    """Radon projection angles, evenly spaced over [0, π)."""
    radon_peaks: int = 2
    """Strongest line integrals kept per angle."""
    orientation_bins: int = 15
    """Bins of the structure-tensor orientation histogram over (-π/2, π/2]."""
    tensor_sigma: float = 1.5
    """Gaussian integration scale of the structure tensor, px."""
    flow: bool = False
    """Append the optical-flow statistics (previous → this frame) to each window's block; off
    by default: they measure the drone's own turn (see the class docstring)."""
    flow_downsample: int = 2
    """Optical flow is computed on the frame shrunk by this factor (speed); 1 = full size."""
    flow_levels: int = 2
    """Pyramid levels of the Lucas–Kanade flow (each halves the size)."""
    flow_iterations: int = 2
    """Lucas–Kanade refinements per pyramid level."""
    flow_sigma: float = 2.0
    """Gaussian window of the Lucas–Kanade least squares, px at each level."""

    def __post_init__(self) -> None:
        if self.image_size < 16:
            raise ValueError(f"image_size must be >= 16 px, got {self.image_size}")
        if len(self.grid) != 2 or min(self.grid) < 1:
            raise ValueError(f"grid must be two positive counts (rows, cols), got {self.grid}")
        for n in self.grid:
            if self.image_size % n:
                raise ValueError(f"grid {self.grid} does not divide image_size {self.image_size}")
        if self.radon_angles < 1 or self.radon_peaks < 1:
            raise ValueError(
                f"radon_angles and radon_peaks must be >= 1, got "
                f"{self.radon_angles}, {self.radon_peaks}"
            )
        if self.orientation_bins < 2:
            raise ValueError(f"orientation_bins must be >= 2, got {self.orientation_bins}")
        if self.tensor_sigma <= 0 or self.flow_sigma <= 0:
            raise ValueError(
                f"tensor_sigma and flow_sigma must be > 0, got "
                f"{self.tensor_sigma}, {self.flow_sigma}"
            )
        if self.flow_downsample < 1 or self.image_size % self.flow_downsample:
            raise ValueError(
                f"flow_downsample must be >= 1 and divide image_size, got {self.flow_downsample}"
            )
        if self.flow_levels < 1 or self.flow_iterations < 1:
            raise ValueError(
                f"flow_levels and flow_iterations must be >= 1, got "
                f"{self.flow_levels}, {self.flow_iterations}"
            )
        side = self.image_size // self.flow_downsample
        if side % (2 ** (self.flow_levels - 1)) or side // 2 ** (self.flow_levels - 1) < 8:
            raise ValueError(
                f"{self.flow_levels} flow levels do not fit a {side} px flow image "
                "(each level halves it, the coarsest must be >= 8 px)"
            )
        if (self.image_size // self.grid[0]) % self.flow_downsample or (
            self.image_size // self.grid[1]
        ) % self.flow_downsample:
            raise ValueError(
                f"flow_downsample {self.flow_downsample} must divide the window size "
                f"{self.image_size // self.grid[0]}×{self.image_size // self.grid[1]}"
            )

    @property
    def n_windows(self) -> int:
        """Windows per frame."""
        return self.grid[0] * self.grid[1]

    @property
    def window_shape(self) -> tuple[int, int]:
        """(height, width) of one window, px."""
        return self.image_size // self.grid[0], self.image_size // self.grid[1]

    @property
    def groups(self) -> tuple[str, ...]:
        """The feature groups computed, in ``GROUPS`` order (``flow`` only with ``flow=True``)."""
        return GROUPS if self.flow else tuple(g for g in GROUPS if g != FLOW)

    def group_sizes(self) -> dict[str, int]:
        """Features per window of each computed group (`groups`), in ``GROUPS`` order."""
        sizes = {
            RADON: self.radon_angles * self.radon_peaks,
            TENSOR: self.orientation_bins,
            LAWS: len(LAWS_MASKS),
            FLOW: len(FLOW_STATS),
        }
        return {g: sizes[g] for g in self.groups}

    @property
    def per_window(self) -> int:
        """Features per window."""
        return sum(self.group_sizes().values())

    @property
    def dim(self) -> int:
        """Length of a frame's feature vector."""
        return self.n_windows * self.per_window


# --- image helpers -------------------------------------------------------------------------


def check_frame(image: np.ndarray, size: int) -> None:
    """Refuse anything but a uint8 (size, size, 3) RGB frame, naming what came."""
    if (
        not isinstance(image, np.ndarray)
        or image.dtype != np.uint8
        or image.shape != (size, size, 3)
    ):
        got = (
            f"{image.dtype} {image.shape}"
            if isinstance(image, np.ndarray)
            else type(image).__name__
        )
        raise OrchardNavError(f"expected a uint8 ({size}, {size}, 3) RGB frame, got {got}")


def rgb_to_ycrcb(image: np.ndarray) -> np.ndarray:
    """ITU-R BT.601 YCrCb of an RGB frame.

    Args:
        image: uint8 (H, W, 3) RGB.

    Returns:
        float32 (3, H, W): Y in [0, 1], Cr and Cb centred on 0 (about ±0.5).
    """
    rgb = image.astype(np.float32) * np.float32(1.0 / 255.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    y = 0.299 * r + 0.587 * g + 0.114 * b
    return np.stack([y, 0.713 * (r - y), 0.564 * (b - y)]).astype(np.float32)


def to_gray(image: np.ndarray) -> np.ndarray:
    """Luma (BT.601) of an RGB frame: uint8 (H, W, 3) → float32 (H, W) in [0, 1]."""
    rgb = image.astype(np.float32) * np.float32(1.0 / 255.0)
    return (0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]).astype(np.float32)


def windows(channel: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """Split an image into its grid of windows.

    Args:
        channel: (..., H, W) image(s); the grid must divide H and W.
        grid: (rows, cols).

    Returns:
        (..., rows * cols, H / rows, W / cols), windows in row-major order.
    """
    *lead, h, w = channel.shape
    gr, gc = grid
    x = channel.reshape(*lead, gr, h // gr, gc, w // gc)
    x = np.moveaxis(x, -3, -2)  # (..., gr, gc, wh, ww)
    return x.reshape(*lead, gr * gc, h // gr, w // gc)


def gradients(gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sobel derivatives of a gray image, per pixel: (gx, gy), each (H, W), x right, y down."""
    gx = ndimage.sobel(gray, axis=1, mode="reflect") * np.float32(0.125)
    gy = ndimage.sobel(gray, axis=0, mode="reflect") * np.float32(0.125)
    return gx, gy


# --- Radon ---------------------------------------------------------------------------------


def radon_angles(n: int) -> np.ndarray:
    """The ``n`` Radon angles, rad, evenly spaced over [0, π)."""
    return np.arange(n) * (math.pi / n)


@functools.lru_cache(maxsize=16)
def _radon_matrix(h: int, w: int, n_angles: int) -> tuple[sparse.csr_matrix, int]:
    """Sparse (n_angles · n_bins, h · w) matrix summing pixels into projection bins."""
    ys, xs = np.mgrid[0:h, 0:w]
    x = (xs - (w - 1) / 2.0).ravel()
    y = (ys - (h - 1) / 2.0).ravel()
    radius = int(math.ceil(math.hypot(h, w) / 2.0))
    n_bins = 2 * radius + 1
    theta = radon_angles(n_angles)
    s = np.cos(theta)[:, None] * x[None, :] + np.sin(theta)[:, None] * y[None, :]
    bins = np.clip(np.rint(s).astype(np.int64) + radius, 0, n_bins - 1)  # (A, h*w)
    rows = (np.arange(n_angles)[:, None] * n_bins + bins).ravel()
    cols = np.tile(np.arange(h * w), n_angles)
    data = np.full(rows.shape, 1.0 / max(h, w), dtype=np.float32)
    mat = sparse.csr_matrix((data, (rows, cols)), shape=(n_angles * n_bins, h * w))
    return mat, n_bins


def radon_transform(wins: np.ndarray, n_angles: int) -> np.ndarray:
    """Discrete Radon transform of each window (nearest-bin line sums).

    Args:
        wins: (N, h, w) windows.
        n_angles: projection angles over [0, π) (``radon_angles``).

    Returns:
        (N, n_angles, n_bins) line integrals divided by max(h, w), so a full-length line of
        value v gives v whatever the window size. Bin ``n_bins // 2`` passes the window centre.
    """
    n, h, w = wins.shape
    mat, n_bins = _radon_matrix(h, w, n_angles)
    proj = mat @ wins.reshape(n, h * w).T  # (A * bins, N)
    return np.ascontiguousarray(proj.reshape(n_angles, n_bins, n).transpose(2, 0, 1))


def radon_features(
    edge: np.ndarray, grid: tuple[int, int], n_angles: int, peaks: int
) -> np.ndarray:
    """The ``peaks`` strongest Radon line integrals of the edge map at each angle, per window.

    Args:
        edge: (H, W) gradient magnitude, ≥ 0.
        grid: window grid (rows, cols).
        n_angles: Radon angles over [0, π).
        peaks: values kept per angle, strongest first.

    Returns:
        (n_windows, n_angles, peaks).
    """
    proj = radon_transform(windows(edge, grid), n_angles)  # (N, A, bins)
    top = np.partition(proj, proj.shape[-1] - peaks, axis=-1)[..., -peaks:]
    return -np.sort(-top, axis=-1)


# --- structure tensor ----------------------------------------------------------------------


def structure_tensor(
    gx: np.ndarray, gy: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian-averaged structure tensor (Jxx, Jxy, Jyy), each (H, W), of gradients gx, gy."""
    jxx = ndimage.gaussian_filter(gx * gx, sigma, mode="reflect")
    jxy = ndimage.gaussian_filter(gx * gy, sigma, mode="reflect")
    jyy = ndimage.gaussian_filter(gy * gy, sigma, mode="reflect")
    return jxx, jxy, jyy


def orientation_histogram(
    gx: np.ndarray, gy: np.ndarray, grid: tuple[int, int], bins: int, sigma: float
) -> np.ndarray:
    """Histogram of structure-tensor orientations per window.

    The orientation φ = ½ atan2(2 Jxy, Jxx − Jyy) ∈ (-π/2, π/2] is the dominant gradient
    direction (0 for a vertical edge, ±π/2 for a horizontal one); each pixel votes with the
    tensor's anisotropy λ1 − λ2, so flat and isotropic regions count little.
    Bin k covers [-π/2 + kπ/bins, -π/2 + (k+1)π/bins), so with 15 bins φ = 0 is the centre of
    bin 7.

    Args:
        gx, gy: (H, W) image gradients.
        grid: window grid (rows, cols).
        bins: histogram bins.
        sigma: structure-tensor integration scale, px.

    Returns:
        (n_windows, bins), each the summed weight over the window's pixels / pixel count.
    """
    jxx, jxy, jyy = structure_tensor(gx, gy, sigma)
    diff = jxx - jyy
    phi = 0.5 * np.arctan2(2.0 * jxy, diff)
    weight = np.sqrt(diff * diff + 4.0 * jxy * jxy)
    idx = np.floor((phi + math.pi / 2) * (bins / math.pi)).astype(np.int64) % bins
    w_idx = windows(idx, grid)  # (N, h, w)
    w_wt = windows(weight, grid)
    n, h, w = w_idx.shape
    flat = (np.arange(n)[:, None, None] * bins + w_idx).ravel()
    hist = np.bincount(flat, weights=w_wt.ravel(), minlength=n * bins)
    return (hist.reshape(n, bins) / (h * w)).astype(np.float32)


# --- Laws' masks ---------------------------------------------------------------------------


def laws_features(ycrcb: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """Laws' texture-mask responses (``LAWS_MASKS``) averaged per window.

    Args:
        ycrcb: float32 (3, H, W) from `rgb_to_ycrcb`.
        grid: window grid (rows, cols).

    Returns:
        (n_windows, len(LAWS_MASKS)): the mean response for L5L5 masks (local mean), the mean
        absolute response (texture energy) for the others.
    """
    channels = {"Y": ycrcb[0], "Cr": ycrcb[1], "Cb": ycrcb[2]}
    vertical: dict[tuple[str, str], np.ndarray] = {}
    maps = []
    for chan, kv, kh in LAWS_MASKS:
        if (chan, kv) not in vertical:
            vertical[chan, kv] = ndimage.correlate1d(
                channels[chan], _LAWS_1D[kv], axis=0, mode="reflect"
            )
        resp = ndimage.correlate1d(vertical[chan, kv], _LAWS_1D[kh], axis=1, mode="reflect")
        maps.append(resp if (kv, kh) == ("L5", "L5") else np.abs(resp))
    stack = windows(np.stack(maps), grid)  # (M, N, h, w)
    return stack.mean(axis=(-2, -1)).T.astype(np.float32)


# --- optical flow --------------------------------------------------------------------------


def _downsample(img: np.ndarray, factor: int) -> np.ndarray:
    """Block mean by an integer factor: (H, W) → (H / factor, W / factor)."""
    if factor == 1:
        return img
    h, w = img.shape
    return img.reshape(h // factor, factor, w // factor, factor).mean(axis=(1, 3))


def _lk_step(prev: np.ndarray, curr: np.ndarray, flow: np.ndarray, sigma: float) -> np.ndarray:
    """One Lucas–Kanade update of ``flow`` (2, H, W) from ``prev`` to ``curr`` (H, W)."""
    h, w = prev.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    warped = ndimage.map_coordinates(
        curr, [ys + flow[1], xs + flow[0]], order=1, mode="nearest"
    )  # curr sampled where prev's pixels moved to
    gx = np.gradient(prev, axis=1)
    gy = np.gradient(prev, axis=0)
    it = warped - prev
    g = functools.partial(ndimage.gaussian_filter, sigma=sigma, mode="nearest")
    sxx, sxy, syy = g(gx * gx), g(gx * gy), g(gy * gy)
    sxt, syt = g(gx * it), g(gy * it)
    eps = 1e-6
    det = (sxx + eps) * (syy + eps) - sxy * sxy
    du = -((syy + eps) * sxt - sxy * syt) / det
    dv = -((sxx + eps) * syt - sxy * sxt) / det
    return flow + np.stack([du, dv]).astype(np.float32)


def optical_flow(
    prev: np.ndarray, curr: np.ndarray, levels: int = 2, iterations: int = 2, sigma: float = 2.0
) -> np.ndarray:
    """Dense coarse-to-fine Lucas–Kanade optical flow.

    Args:
        prev: float32 (H, W) gray frame at t − 1; H and W divisible by 2 ** (levels − 1).
        curr: float32 (H, W) gray frame at t.
        levels: pyramid levels (each halves the size).
        iterations: Lucas–Kanade refinements per level.
        sigma: Gaussian least-squares window, px at each level.

    Returns:
        float32 (2, H, W): (x, y) displacement of the content from ``prev`` to ``curr``,
        px/frame (x right, y down): content shifted 2 px to the right gives flow x ≈ +2.
    """
    pyr_prev, pyr_curr = [prev.astype(np.float32)], [curr.astype(np.float32)]
    for _ in range(levels - 1):
        pyr_prev.append(_downsample(ndimage.gaussian_filter(pyr_prev[-1], 1.0), 2))
        pyr_curr.append(_downsample(ndimage.gaussian_filter(pyr_curr[-1], 1.0), 2))
    flow = np.zeros((2, *pyr_prev[-1].shape), dtype=np.float32)
    for level in range(levels - 1, -1, -1):
        if level < levels - 1:
            flow = 2.0 * np.repeat(np.repeat(flow, 2, axis=1), 2, axis=2)
        for _ in range(iterations):
            flow = _lk_step(pyr_prev[level], pyr_curr[level], flow, sigma)
    return flow


def flow_features(flow: np.ndarray | None, grid: tuple[int, int]) -> np.ndarray:
    """Optical-flow statistics per window (``FLOW_STATS``).

    Args:
        flow: float32 (2, H, W) from `optical_flow`, or None (no previous frame) for zeros.
        grid: window grid (rows, cols).

    Returns:
        (n_windows, 5): max magnitude, mean x, mean y, std x, std y, px/frame.
    """
    n = grid[0] * grid[1]
    if flow is None:
        return np.zeros((n, len(FLOW_STATS)), dtype=np.float32)
    w = windows(flow, grid).reshape(2, n, -1)  # (2, N, h*w)
    mag = np.sqrt(w[0] ** 2 + w[1] ** 2).max(axis=-1)
    mean = w.mean(axis=-1)
    std = w.std(axis=-1)
    return np.stack([mag, mean[0], mean[1], std[0], std[1]], axis=-1).astype(np.float32)


# --- a frame's feature vector --------------------------------------------------------------


def frame_features(
    image: np.ndarray,
    previous: np.ndarray | None = None,
    cfg: Ross2013FeatureConfig | None = None,
) -> np.ndarray:
    """The Ross et al. (2013) feature vector of one frame.

    Args:
        image: uint8 (S, S, 3) RGB frame, S = ``cfg.image_size``.
        previous: the frame one tick earlier in the same flight, same format, or None for the
            first frame (its flow statistics are then zero); unused unless ``cfg.flow``.
        cfg: feature settings (defaults when None).

    Returns:
        float32 (cfg.dim,): per window (row-major over the grid), the blocks
        radon (angles × peaks, strongest first) | tensor (bins) | laws (masks) [| flow (5)].
    """
    cfg = cfg or Ross2013FeatureConfig()
    check_frame(image, cfg.image_size)
    ycrcb = rgb_to_ycrcb(image)
    gray = ycrcb[0]
    gx, gy = gradients(gray)
    edge = np.sqrt(gx * gx + gy * gy)
    n = cfg.n_windows
    blocks = [
        radon_features(edge, cfg.grid, cfg.radon_angles, cfg.radon_peaks).reshape(n, -1),
        orientation_histogram(gx, gy, cfg.grid, cfg.orientation_bins, cfg.tensor_sigma),
        laws_features(ycrcb, cfg.grid),
    ]
    if cfg.flow:
        flow = None
        if previous is not None:
            check_frame(previous, cfg.image_size)
            f = cfg.flow_downsample
            flow = optical_flow(
                _downsample(to_gray(previous), f),
                _downsample(gray, f),
                cfg.flow_levels,
                cfg.flow_iterations,
                cfg.flow_sigma,
            ) * np.float32(f)  # px/frame of the full-size frame
        blocks.append(flow_features(flow, cfg.grid))
    return np.concatenate(blocks, axis=1).reshape(-1).astype(np.float32)


def sequence_features(
    images: np.ndarray,
    episodes: np.ndarray,
    cfg: Ross2013FeatureConfig | None = None,
    mirror: bool = False,
) -> np.ndarray:
    """Features of frames ordered by tick within each episode.

    With ``cfg.flow``, the flow of a frame is taken against the frame before it when that one
    belongs to the same episode, and is zero for an episode's first frame.

    Args:
        images: uint8 (N, S, S, 3) RGB frames, consecutive ticks of each episode in order.
        episodes: (N,) episode id of each frame.
        cfg: feature settings.
        mirror: describe the horizontally flipped frames instead (flow against the flipped
            previous frame), for flip augmentation.

    Returns:
        float32 (N, cfg.dim).
    """
    cfg = cfg or Ross2013FeatureConfig()
    images = np.asarray(images)
    episodes = np.asarray(episodes)
    if images.ndim != 4 or episodes.shape != images.shape[:1]:
        raise OrchardNavError(
            f"expected (N, S, S, 3) frames and (N,) episode ids, got {images.shape} and "
            f"{episodes.shape}"
        )
    if mirror:
        images = images[:, :, ::-1]
    out = np.empty((len(images), cfg.dim), dtype=np.float32)
    for i in range(len(images)):
        prev = images[i - 1] if i > 0 and episodes[i - 1] == episodes[i] else None
        out[i] = frame_features(
            np.ascontiguousarray(images[i]),
            None if prev is None else np.ascontiguousarray(prev),
            cfg,
        )
    return out
