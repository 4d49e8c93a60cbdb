"""baseline1: Ross et al. (2013) visual features + ridge regression to the yaw-rate command.

Each frame becomes the feature vector of `orchardnav.models.features` (Radon, structure-tensor
orientations, Laws' masks over a grid of windows; the optical-flow statistics only with
``features.flow``, off by default because they read the drone's own yaw rate, i.e. its last
command, see `Ross2013FeatureConfig.flow`); the features are standardised
and a ridge regression maps them to the command, the regularisation chosen by cross-validation
over whole episodes (`fit_ridge`). The fitted regression is a small `nn.Module` of buffers
(`Ross2013Model`), so it is saved and loaded as a safetensors checkpoint like every other model.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from orchardnav.data.cache import resize_frame
from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE
from orchardnav.models.checkpoint import WEIGHTS_FILE, config_of, load_weights, read_run_config
from orchardnav.models.features import Ross2013FeatureConfig, frame_features

log = logging.getLogger(__name__)

NAME = "ross2013"
"""Registry name."""


@dataclass(frozen=True)
class Ross2013Config:
    """The feature settings the regression was fitted on (they fix the feature vector)."""

    features: Ross2013FeatureConfig = field(default_factory=Ross2013FeatureConfig)
    """How frames become feature vectors."""


class Ross2013Model(nn.Module):
    """Standardise → linear: features (B, D) → command (B,), unclipped.

    All parameters are buffers (mean, scale, coefficients, intercept, the chosen α): the fit
    is closed-form (`fit_ridge`), never by gradient descent.
    """

    def __init__(self, cfg: Ross2013Config | None = None) -> None:
        super().__init__()
        self.cfg = cfg or Ross2013Config()
        dim = self.cfg.features.dim
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("scale", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("coef", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("intercept", torch.zeros((), dtype=torch.float64))
        self.register_buffer("alpha", torch.zeros((), dtype=torch.float64))

    def set_fit(self, fit: RidgeFit) -> None:
        """Take the standardisation and regression of ``fit``."""
        dim = self.cfg.features.dim
        if fit.coef.shape != (dim,):
            raise ValueError(f"fit has {fit.coef.shape} coefficients, the model {dim}")
        self.mean.copy_(torch.from_numpy(fit.mean))
        self.scale.copy_(torch.from_numpy(fit.scale))
        self.coef.copy_(torch.from_numpy(fit.coef))
        self.intercept.fill_(fit.intercept)
        self.alpha.fill_(fit.alpha)

    def predict(self, features: np.ndarray) -> np.ndarray:
        """features: (B, D) or (D,) → (B,) or () command, unclipped."""
        # (x - mean) / scale · coef + b, folded into one dot product
        w = (self.coef / self.scale).numpy()
        b = float(self.intercept) - float(np.dot(self.mean.numpy(), w))
        return np.asarray(features, dtype=np.float64) @ w + b

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """features: (B, D) → (B,) command, unclipped."""
        z = (features.to(torch.float64) - self.mean) / self.scale
        return (z @ self.coef + self.intercept).to(features.dtype)


RIDGE_EDGE_EXTENSIONS = 4
"""How many times `fit_ridge` extends its α grid upward (three steps each) past a best α at its top."""


@dataclass(frozen=True)
class RidgeFit:
    """A fitted standardised ridge regression and how α was chosen."""

    mean: np.ndarray
    """(D,) feature mean over the training set."""
    scale: np.ndarray
    """(D,) feature std (1 where a feature is constant)."""
    coef: np.ndarray
    """(D,) coefficients on the standardised features."""
    intercept: float
    """Command at the mean features."""
    alpha: float
    """The chosen regularisation strength."""
    cv_mse: dict[float, float]
    """Mean validation MSE of every candidate α over the folds."""


def fit_ridge(
    features: np.ndarray,
    commands: np.ndarray,
    groups: np.ndarray | None = None,
    alphas: tuple[float, ...] = tuple(float(a) for a in np.logspace(-2, 5, 15)),
    folds: int = 5,
) -> RidgeFit:
    """Standardise the features and fit ridge regression, α by grouped cross-validation.

    Frames of one flight are strongly correlated, so the folds hold out whole groups
    (episodes) when there are at least two; otherwise contiguous blocks of frames. Each fold
    refits the scaler on its training part (scikit-learn ``Pipeline`` in ``GridSearchCV``).
    When the best α is the largest candidate, the grid goes on upward at its top step (up to
    `RIDGE_EDGE_EXTENSIONS` times): an α at the edge is not the best one, only the best tried.

    Args:
        features: (N, D) frame features.
        commands: (N,) target commands in [-1, 1].
        groups: (N,) episode id of each frame, or None.
        alphas: candidate regularisation strengths (> 0).
        folds: cross-validation folds (at most the number of groups).

    Returns:
        The fit refitted on all the data with the best α.
    """
    from sklearn.linear_model import Ridge
    from sklearn.model_selection import GridSearchCV, GroupKFold, KFold
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(commands, dtype=np.float64).reshape(-1)
    if x.ndim != 2 or len(x) != len(y):
        raise ValueError(f"expected (N, D) features and (N,) commands, got {x.shape}, {y.shape}")
    if not alphas or min(alphas) <= 0:
        raise ValueError(f"alphas must be positive, got {alphas}")
    n_groups = 0 if groups is None else len(np.unique(groups))
    if n_groups >= 2:
        k = min(folds, n_groups)
        cv = GroupKFold(n_splits=k)
    else:
        k = min(folds, len(y))
        cv = KFold(n_splits=k, shuffle=False)
        groups = None
    if k < 2:
        raise ValueError(f"cross-validation needs at least 2 samples, got {len(y)}")
    grid = sorted({float(a) for a in alphas})
    step = grid[-1] / grid[-2] if len(grid) > 1 else 10.0
    cv_mse: dict[float, float] = {}
    for _ in range(1 + RIDGE_EDGE_EXTENSIONS):
        search = GridSearchCV(make_pipeline(StandardScaler(), Ridge()), {"ridge__alpha": grid}, cv=cv,
                              scoring="neg_mean_squared_error", refit=False)
        search.fit(x, y, groups=groups)
        cv_mse.update({float(a): float(-s) for a, s in zip(
            search.cv_results_["param_ridge__alpha"], search.cv_results_["mean_test_score"], strict=True)})
        alpha = min(cv_mse, key=cv_mse.__getitem__)
        if len(cv_mse) < 2 or alpha < max(cv_mse):
            break
        grid = [alpha * step ** i for i in range(1, 4)]
    fitted = make_pipeline(StandardScaler(), Ridge(alpha=alpha)).fit(x, y)
    scaler, ridge = fitted[0], fitted[1]
    log.info("ridge: alpha %.3g chosen by %d-fold CV (val MSE %.4f)", alpha, k, cv_mse[alpha])
    return RidgeFit(
        mean=scaler.mean_.astype(np.float64),
        scale=scaler.scale_.astype(np.float64),
        coef=np.asarray(ridge.coef_, dtype=np.float64).reshape(-1),
        intercept=float(ridge.intercept_),
        alpha=alpha,
        cv_mse=cv_mse,
    )


def prepare_frame(image: np.ndarray, size: int) -> np.ndarray:
    """Any uint8 (H, W, 3) RGB frame → uint8 (size, size, 3), resized as the dataset's frames."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise OrchardNavError(
            f"expected a uint8 (H, W, 3) RGB frame, got {image.dtype} {image.shape}"
        )
    if image.shape[:2] == (size, size):
        return image

    return np.ascontiguousarray(resize_frame(image, size).transpose(1, 2, 0))


class Ross2013Controller:
    """baseline1 behind the `Controller` protocol.

    It keeps the previous frame for the optical-flow features (used with ``features.flow``);
    `reset` forgets it, so the first frame of a flight has zero flow, as the first tick of an
    episode has in training.
    """

    def __init__(self, model: Ross2013Model) -> None:
        self.model = model.eval()
        self.cfg = model.cfg.features
        self._previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous frame."""
        self._previous = None

    def features(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """This tick's feature vector (D,); remembers the frame for the next tick's flow."""
        frame = prepare_frame(obs[OBS_IMAGE], self.cfg.image_size)
        feats = frame_features(frame, self._previous, self.cfg)
        self._previous = frame
        return feats

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """The command for this tick, in [-1, 1]."""
        return float(np.clip(self.model.predict(self.features(obs)), -1.0, 1.0))


def load_ross2013_controller(run_dir: str | Path, device: str = "cpu") -> Ross2013Controller:
    """The controller of an ``orchardnav train baseline ross2013`` run (runs on the CPU).

    ``device`` is accepted for the loaders' common signature and ignored: the features are
    numpy.
    """
    run = read_run_config(run_dir, model=NAME)
    model = Ross2013Model(config_of(Ross2013Config, run))
    load_weights(model, Path(run_dir) / WEIGHTS_FILE, NAME)
    return Ross2013Controller(model)
