"""Fit baseline1, Ross et al. (2013) features + ridge regression (paper, Sec. 4.2).

``train_ross2013(data, out)`` → a run folder (``orchardnav.models.checkpoint``) that
``orchardnav.models.registry.load_controller(out)`` flies.

Every demonstration frame becomes the Ross et al. (2013) feature vector (with
``features.flow`` — off by default: it reads the drone's own turn — its optical flow taken
against the previous tick of the same episode, whoever flew it; zero for an episode's first
tick); with ``mirror`` each frame also counts mirrored (the previous frame mirrored too,
command negated), as the flip augmentation does for the networks. Ridge regression on the
standardised features, α chosen by cross-validation over the training episodes (`fit_ridge`);
the held-out episodes give the validation error in ``metrics.json``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.config import to_dict
from orchardnav.data.schema import episode_name
from orchardnav.errors import OrchardNavError
from orchardnav.keys import PILOT
from orchardnav.models.checkpoint import WEIGHTS_FILE, Provenance, RunConfig, save_weights
from orchardnav.models.features import sequence_features
from orchardnav.models.ross2013 import NAME, Ross2013Config, Ross2013Model, fit_ridge
from orchardnav.progress import progress_bar
from orchardnav.train.common import (
    check_selection,
    finish_run,
    load_demonstrations,
    open_dataset,
    run_folder_guard,
    split,
    start_run,
)

log = logging.getLogger(__name__)

METRICS_FILE = "metrics.json"
"""The run's fit summary: chosen α, cross-validation errors, training and validation MSE."""


@dataclass(frozen=True)
class Ross2013TrainConfig:
    """How to fit baseline1."""

    model: Ross2013Config = field(default_factory=Ross2013Config)
    """Feature settings (they fix the feature vector the regression reads)."""
    alphas: tuple[float, ...] = tuple(float(a) for a in np.logspace(-2, 5, 15))
    """Candidate ridge strengths; cross-validation picks one."""
    cv_folds: int = 5
    """Cross-validation folds over the training episodes."""
    mirror: bool = True
    """Also fit on the mirrored frames with negated commands (the networks' flip)."""
    val_fraction: float = 0.1
    """Share of episodes held out for the validation error (same split as the networks)."""
    seed: int = 0
    """Seeds the episode split."""
    controlled_by: str = PILOT
    """Ticks to learn from: ``pilot`` (the paper), ``agent`` or ``all``."""
    label: str = "pilot_command"
    """Target column: ``pilot_command`` (the pilot's own, also where a demonstration was
    perturbed) or ``command`` (what flew)."""
    progress: bool = True
    """Show progress bars."""

    def __post_init__(self) -> None:
        if not self.alphas or min(self.alphas) <= 0:
            raise ValueError(f"alphas must be one or more positive numbers, got {self.alphas}")
        if self.cv_folds < 2:
            raise ValueError(f"cv_folds must be >= 2, got {self.cv_folds}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        check_selection(self.controlled_by, self.label)


def demonstration_features(
    demos: Any, cfg: Ross2013Config, mirror: bool = False, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Ross et al. features of every demonstration (any flow against the episode's previous tick).

    Features are kept per episode beside the frame cache (`FeatureCache`), so the loop's next
    fit computes only the ticks it has not seen: an episode's frames never change (a changed
    episode has a new fingerprint and is described again).

    Args:
        demos: a `Demonstrations` set (its frame cache holds every tick of each episode, so
            the previous tick is there even when someone else flew it).
        cfg: feature settings; ``cfg.features.image_size`` must be the set's frame size.
        mirror: describe the mirrored frames (and mirrored previous frames) instead.
        progress: show a progress bar.

    Returns:
        (features float32 (N, D), episode id (N,)).
    """

    if demos.size != cfg.features.image_size:
        raise ValueError(
            f"demonstrations are {demos.size} px, the features read {cfg.features.image_size}"
        )
    out = np.empty((len(demos), cfg.features.dim), dtype=np.float32)
    groups = np.empty(len(demos), dtype=np.int64)
    by_episode: dict[int, list[tuple[int, int]]] = {}
    for i in range(len(demos)):
        eid, tick = demos.index(i)
        by_episode.setdefault(eid, []).append((i, tick))
        groups[i] = eid
    cache = FeatureCache(demos, cfg, mirror)
    bar = progress_bar(total=len(demos), desc="features", disable=not progress, leave=False)
    for eid, items in by_episode.items():
        have = cache.load(eid)
        known = len(have)
        frames = demos.cache.frames(eid)  # (T, 3, S, S) uint8, every tick of the episode
        for i, tick in items:
            if tick not in have:
                pair = np.asarray(frames[max(tick - 1, 0) : tick + 1]).transpose(0, 2, 3, 1)
                episodes = np.array([0, 0]) if tick > 0 else np.array([0])
                have[tick] = sequence_features(pair, episodes, cfg.features, mirror=mirror)[-1]
            out[i] = have[tick]
            bar.update()
        if len(have) > known:
            cache.save(eid, have)
    bar.close()
    return out, groups


class FeatureCache:
    """Per-episode Ross et al. features of a dataset's ticks, in ``<frame cache>/../ross2013-<key>/``.

    ``key`` hashes the feature settings (and the mirroring); each episode's file records the
    fingerprint of the episode it describes, and a file of an older fingerprint is ignored.
    Writes are atomic (written aside, renamed), so a killed fit leaves no half file.
    """

    def __init__(self, demos: Any, cfg: Ross2013Config, mirror: bool) -> None:
        settings = json.dumps([to_dict(cfg.features), mirror], sort_keys=True)
        key = hashlib.sha1(settings.encode()).hexdigest()[:12]
        self.dir = Path(demos.cache.dir).parent / f"ross2013-{key}"
        self.ds = demos.cache.ds

    def _path(self, eid: int) -> Path:
        return self.dir / f"{episode_name(eid)}.npz"

    def load(self, eid: int) -> dict[int, np.ndarray]:
        """Tick → features (D,) of episode ``eid`` already described (empty if none or stale)."""
        path = self._path(eid)
        if not path.is_file():
            return {}
        try:
            with np.load(path) as z:
                if str(z["fingerprint"]) != self.ds.fingerprint(eid):
                    return {}
                return {int(t): f for t, f in zip(z["ticks"], z["features"], strict=True)}
        except (OSError, ValueError, KeyError):
            return {}  # unreadable: describe it again

    def save(self, eid: int, features: dict[int, np.ndarray]) -> None:
        """Keep ``features`` (tick → (D,)) of episode ``eid``."""
        self.dir.mkdir(parents=True, exist_ok=True)
        ticks = np.array(sorted(features), dtype=np.int64)
        tmp = self.dir / f".{episode_name(eid)}.tmp.npz"
        np.savez(tmp, fingerprint=self.ds.fingerprint(eid), ticks=ticks,
                 features=np.stack([features[t] for t in ticks]).astype(np.float32))
        os.replace(tmp, self._path(eid))


@run_folder_guard
def train_ross2013(
    data: Any,
    out_dir: str | Path,
    cfg: Ross2013TrainConfig | None = None,
    max_iteration: int | None = None,
    episodes: list[int] | None = None,
    resume: bool = False,
    cache_dir: str | Path | None = None,
) -> Path:
    """Fit baseline1 on the demonstrations in ``data``; returns ``out_dir``.

    Args:
        data: a flight dataset path or `FlightDataset`.
        out_dir: the run folder to write.
        cfg: settings (default: `Ross2013TrainConfig`'s).
        max_iteration: use demonstrations of imitation iterations ≤ this (default all).
        episodes: episode ids to use (default all); split by episode into train/val.
        resume: must be False: the fit is closed-form, there is nothing to resume (taken so
            every baseline's train function has the same signature).
        cache_dir: where the resized-frame cache lives (default inside the dataset).

    Returns:
        ``out_dir``, holding ``model.safetensors`` (the standardisation and regression),
        ``config.yaml``, ``provenance.yaml`` and ``metrics.json`` (chosen α, the
        cross-validation errors, training and validation MSE, feature time per frame, ms).
    """
    if resume:
        raise OrchardNavError(f"{NAME} fits in closed form: there is nothing to resume")
    if data is None:
        raise OrchardNavError(f"{NAME}: training needs a dataset (--data)")
    cfg = cfg or Ross2013TrainConfig()
    out_dir = Path(out_dir)
    ds = open_dataset(data)
    train_ids, val_ids = split(ds, cfg.val_fraction, cfg.seed, episodes, cfg.controlled_by,
                               cfg.label, max_iteration)
    run_cfg = RunConfig(
        NAME, to_dict(cfg.model), to_dict(cfg), extra={"max_iteration": max_iteration}
    )
    prov = Provenance(
        dataset=str(Path(ds.root).resolve()),
        train_episodes=tuple(train_ids),
        val_episodes=tuple(val_ids),
        max_iteration=max_iteration,
    )
    prov = start_run(out_dir, run_cfg, cfg, prov, resume=False)
    size = cfg.model.features.image_size
    sel = (cfg.controlled_by, cfg.label, size, max_iteration, cache_dir, cfg.progress)
    train_demos = load_demonstrations(ds, train_ids, *sel)
    if len(train_demos) < 2:
        raise OrchardNavError(
            f"{ds.root}: {len(train_demos)} {cfg.controlled_by} demonstrations in the training "
            f"episodes {train_ids} (max_iteration={max_iteration}); ridge needs at least 2"
        )
    val_demos = load_demonstrations(ds, val_ids, *sel) if val_ids else None

    t0 = time.perf_counter()
    x, groups = demonstration_features(train_demos, cfg.model, progress=cfg.progress)
    ms_per_frame = 1e3 * (time.perf_counter() - t0) / len(train_demos)
    y = train_demos.commands.numpy().astype(np.float64)
    if cfg.mirror:
        xm, _ = demonstration_features(train_demos, cfg.model, mirror=True, progress=cfg.progress)
        x, y, groups = np.concatenate([x, xm]), np.concatenate([y, -y]), np.tile(groups, 2)
    log.info("%s: %d × %d features (%.1f ms/frame)", NAME, *x.shape, ms_per_frame)
    fit = fit_ridge(x, y, groups, cfg.alphas, cfg.cv_folds)
    model = Ross2013Model(cfg.model)
    model.set_fit(fit)

    metrics: dict[str, Any] = {
        "alpha": fit.alpha,
        "cv_mse": {f"{a:.6g}": v for a, v in fit.cv_mse.items()},
        "train_mse": float(np.mean((np.clip(model.predict(x), -1, 1) - y) ** 2)),
        "n_features": int(x.shape[1]),
        "ms_per_frame": ms_per_frame,
    }
    if val_demos is not None and len(val_demos):
        xv, _ = demonstration_features(val_demos, cfg.model, progress=cfg.progress)
        yv = val_demos.commands.numpy().astype(np.float64)
        metrics["val_mse"] = float(np.mean((np.clip(model.predict(xv), -1, 1) - yv) ** 2))
    save_weights(model, out_dir / WEIGHTS_FILE, NAME)
    (out_dir / METRICS_FILE).write_text(json.dumps(metrics, indent=1) + "\n")
    n_val = len(val_demos) if val_demos is not None else 0
    finish_run(out_dir, dataclasses.replace(prov, n_train=len(train_demos), n_val=n_val))
    log.info("%s: alpha %.3g, val MSE %s", NAME, fit.alpha, metrics.get("val_mse", "-"))
    return out_dir
