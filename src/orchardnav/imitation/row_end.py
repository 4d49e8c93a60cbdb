"""A row-end detector fitted on an imitation loop's frames, labelled from the simulator's
geometry, and judged on held-out flights (``orchardnav mission row-end``).

Every recorded tick of the loop (the pilot's and the agent's, all iterations) gets the distance
from the drone to its row's end along the row: the row's last standing tree
(`eval.failures.row_end_x`) less the drone's x, from the flight's track (``iter_K/flights/``).
A tick is *row end* when that distance is at most ``horizon_m``. The frozen encoder of the
loop's VAE turns every ``stride``-th frame into μ; a small MLP head is fitted on half of the
flights (class-balanced cross-entropy), and its threshold is the one at which the flag rises on
time on most of those flights (`choose_threshold`). It is judged on the other half: AUC,
precision and recall per tick, and per flight where the debounced flag first rises (m before
the last tree), on how many flights it rises early (more than ``horizon_m`` + 2 m before the
end) and on how many it never rises.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from orchardnav.data.reader import FlightDataset
from orchardnav.data.torch import TickFrames
from orchardnav.errors import OrchardNavError
from orchardnav.eval.failures import flight_orchard, row_end_x
from orchardnav.eval.metrics import sample_summary
from orchardnav.eval.risk import roc_auc
from orchardnav.eval.rollout import load_result
from orchardnav.imitation.plan import iteration_dir
from orchardnav.models.registry import load_model
from orchardnav.models.row_end import RowEndConfig, RowEndDetector, first_flag, save_row_end
from orchardnav.paths import stored_path
from orchardnav.train.monitor import monitor_parts
from orchardnav.train.policy import encode_frames

DETECTOR_DIR = "detector"
"""The fitted detector's run folder inside the output folder."""
REPORT_FILE = "row_end.json"
"""The report inside the output folder."""
EARLY_MARGIN_M = 2.0
"""A flag that rises more than ``horizon_m`` + this before the row's end is early, m."""
FLIGHT_TAG = "flight:"
"""Episode tag prefix naming the loop flight an episode recorded."""


def flight_key(ds: FlightDataset, eid: int) -> str | None:
    """The loop flight episode ``eid`` recorded (its ``flight:KEY`` tag), or None."""
    for tag in ds.episode(eid).meta.tags:
        if tag.startswith(FLIGHT_TAG):
            return tag[len(FLIGHT_TAG):]
    return None


def row_end_distances(workdir: Path, ds: FlightDataset, eid: int) -> np.ndarray | None:
    """(N,) distance from each tick of episode ``eid`` to its row's end along the row, m
    (positive: the end is ahead), from the loop flight's track; None for an episode that is not
    a simulated loop flight with a saved track."""
    info = ds.episode(eid)
    key, conditions = flight_key(ds, eid), info.meta.conditions
    if key is None or conditions is None:
        return None
    result = load_result(iteration_dir(workdir, int(info.meta.iteration)), key)
    if result is None:
        return None
    if len(result.xy_world) != info.n_ticks:
        raise OrchardNavError(f"{workdir}: flight {key} has {len(result.xy_world)} track points for "
                              f"episode {eid}'s {info.n_ticks} ticks")
    end = row_end_x(flight_orchard(conditions), conditions.row)
    return end - result.xy_world[:, 0]


def last_policy(workdir: Path) -> Path:
    """The policy of the loop's last iteration (``iter_K/policy``)."""
    iters = sorted((int(p.parent.name.split("_")[1]), p) for p in Path(workdir).glob("iter_*/policy")
                   if p.parent.name.split("_")[1].isdigit() and (p / "config.yaml").is_file())
    if not iters:
        raise OrchardNavError(f"{workdir}: no iter_K/policy (a VAE loop's workdir from orchardnav dagger)")
    return iters[-1][1]


def fit_head(detector: RowEndDetector, mu: torch.Tensor, labels: torch.Tensor, epochs: int,
             seed: int) -> None:
    """Fit the head on (M, L) latents and (M,) 0/1 labels: full-batch Adam, class-balanced."""
    torch.manual_seed(seed)
    pos = float(labels.sum())
    neg = float(len(labels) - pos)
    if pos == 0 or neg == 0:
        raise OrchardNavError(f"row-end labels need both classes, got {int(pos)} row-end and {int(neg)} "
                              f"other ticks")
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=torch.tensor(neg / pos))
    opt = torch.optim.Adam(detector.head.parameters(), lr=3e-3, weight_decay=1e-4)
    detector.head.train()
    for _ in range(epochs):
        opt.zero_grad()
        loss = loss_fn(detector.head(mu).squeeze(-1), labels.float())
        loss.backward()
        opt.step()
    detector.head.eval()


def _flight_flags(probs: list[np.ndarray], dists: list[np.ndarray], cfg: RowEndConfig,
                  confirm: int) -> dict[str, Any]:
    """Where each held-out flight's flag first rises, m before the row's end."""
    at, early, missed, reached = [], 0, 0, 0
    for p, d in zip(probs, dists, strict=True):
        i = first_flag(p, cfg.threshold, confirm)
        got_there = bool(np.min(d) <= 0.0)  # the flight passed the last tree
        reached += got_there
        if i is None:
            missed += got_there
            continue
        at.append(float(d[i]))
        early += d[i] > cfg.horizon_m + EARLY_MARGIN_M
    return {"flights": len(probs), "reached_row_end": reached, "flag_at_m_before_end": sample_summary(at),
            "early": int(early), "missed": int(missed)}


THRESHOLDS = tuple(np.round(np.arange(0.5, 0.995, 0.02), 2))
"""Candidate thresholds; `choose_threshold` picks one on the training flights."""


def choose_threshold(probs: list[np.ndarray], dists: list[np.ndarray], horizon_m: float,
                     confirm: int) -> float:
    """The threshold of `THRESHOLDS` at which most of these flights' flags rise on time (at most
    ``horizon_m`` + `EARLY_MARGIN_M` before the row's end); the lowest of equals."""
    def on_time(t: float) -> int:
        got = 0
        for p, d in zip(probs, dists, strict=True):
            i = first_flag(p, t, confirm)
            got += i is not None and d[i] <= horizon_m + EARLY_MARGIN_M
        return got

    scores = [on_time(t) for t in THRESHOLDS]
    return float(THRESHOLDS[int(np.argmax(scores))])


def fit_row_end(workdir: str | Path, out: str | Path, horizon_m: float = 3.0, stride: int = 3,
                hidden: tuple[int, ...] = (64,), confirm_ticks: int = 15, epochs: int = 300, seed: int = 0,
                progress: bool = False) -> dict[str, Any]:
    """Fit a row-end detector on a VAE loop's flights and judge it on half of them.

    Args:
        workdir: a VAE loop's workdir (``orchardnav dagger``, or reproduce's ``W/seed_S/vae``).
        out: the output folder: ``detector/`` (the run folder) and ``row_end.json``.
        horizon_m: a tick is row end when the last tree is at most this far ahead, m.
        stride: every ``stride``-th tick of each flight is used.
        hidden: the head's hidden widths.
        confirm_ticks: ticks in a row at or above the threshold that raise the flag in flight.
        epochs: full-batch steps of the head's fit.
        seed: seeds the split of the flights and the fit.
        progress: progress bars.

    Returns:
        The report written to ``OUT/row_end.json``.
    """
    workdir, out = Path(workdir), Path(out)
    if stride < 1:
        raise OrchardNavError(f"stride must be >= 1, got {stride}")
    vae_run, dataset = monitor_parts(last_policy(workdir))
    ds = FlightDataset(dataset)
    labelled = [(eid, d) for eid in ds.episode_ids if (d := row_end_distances(workdir, ds, eid)) is not None]
    if len(labelled) < 2:
        raise OrchardNavError(f"{workdir}: need at least 2 recorded loop flights with tracks, "
                              f"got {len(labelled)}")
    vae = load_model(vae_run, model="vae")
    cfg = RowEndConfig(vae=vae.cfg, hidden=tuple(hidden), horizon_m=horizon_m, confirm_ticks=confirm_ticks)
    torch.manual_seed(seed)  # the head's initial weights
    detector = RowEndDetector(cfg)
    detector.encoder.load_state_dict(vae.encoder.state_dict())
    selection = [(eid, np.arange(0, len(d), stride)) for eid, d in labelled]
    frames = TickFrames(ds, selection, vae.cfg.image_size, progress=progress)
    mu, _ = encode_frames(detector.encoder, frames, detector.device, False, progress=progress)
    mu = mu[:, 0]  # (M, L)
    dists = [d[ticks] for (_, d), (_, ticks) in zip(labelled, selection, strict=True)]
    sizes = np.cumsum([0] + [len(t) for _, t in selection])
    order = np.random.default_rng(seed).permutation(len(labelled))
    train_idx, val_idx = np.sort(order[len(order) // 2:]), np.sort(order[: len(order) // 2])

    def rows(idx: np.ndarray) -> np.ndarray:
        return np.concatenate([np.arange(sizes[i], sizes[i + 1]) for i in idx])

    labels = torch.from_numpy(np.concatenate(dists) <= horizon_m)
    tr, va = rows(train_idx), rows(val_idx)
    fit_head(detector, mu[tr], labels[tr], epochs, seed)
    confirm = max(1, math.ceil(confirm_ticks / stride))
    with torch.inference_mode():
        p_train = [detector.probabilities_of_latents(mu[sizes[i]:sizes[i + 1]]).numpy() for i in train_idx]
    detector.with_threshold(choose_threshold(p_train, [dists[i] for i in train_idx], horizon_m, confirm))
    cfg = detector.cfg
    with torch.inference_mode():
        p_val = detector.probabilities_of_latents(mu[va]).numpy()
    y_val = labels[va].numpy()
    flag = p_val >= cfg.threshold
    hits = int((flag & y_val).sum())
    with torch.inference_mode():
        per_flight = [detector.probabilities_of_latents(mu[sizes[i]:sizes[i + 1]]).numpy() for i in val_idx]
    ids = [int(labelled[i][0]) for i in range(len(labelled))]
    report = {
        "workdir": str(workdir.resolve()), "horizon_m": horizon_m, "stride": stride,
        "threshold": cfg.threshold, "confirm_ticks": confirm_ticks,
        "train_episodes": [ids[i] for i in train_idx], "held_out_episodes": [ids[i] for i in val_idx],
        "ticks": {"train": len(tr), "held_out": len(va), "held_out_row_end": int(y_val.sum())},
        "held_out": {"auc": roc_auc(p_val, y_val.astype(int)),
                     "precision": hits / int(flag.sum()) if flag.any() else None,
                     "recall": hits / int(y_val.sum()) if y_val.any() else None,
                     **_flight_flags(per_flight, [dists[i] for i in val_idx], cfg, confirm)},
    }
    here = out / DETECTOR_DIR
    save_row_end(detector, here,
                 extra={"workdir": stored_path(workdir, here), "vae_run": stored_path(vae_run, here),
                        "train_episodes": report["train_episodes"]},
                 train={"epochs": epochs, "seed": seed, "stride": stride})
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{REPORT_FILE}.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out / REPORT_FILE)
    return report
