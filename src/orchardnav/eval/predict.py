"""A controller's commands on the ticks of a recorded dataset, beside the pilot's (paper, Sec. 5).

The paper's Discussion compares the histogram of the pilot's commands in the training data
with that of each controller's predictions on the same frames: DroNet's matches it closely
(over-fitting), ross2013's is squeezed towards 0, the VAE controller's lies between.
`dataset_predictions` gives the two arrays those histograms are made of.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from orchardnav.controller import Controller
from orchardnav.data.reader import FlightDataset
from orchardnav.keys import AGENT, OBS_IMAGE, OBS_STATE, PILOT

CONTROLLED_BY: tuple[str, ...] = (PILOT, AGENT, "all")
"""Which ticks `dataset_predictions` may keep: the pilot's, the agent's, or every tick."""


def even_stride(total: int, max_ticks: int, seed: int) -> np.ndarray:
    """Positions (≤ max_ticks,) of an even stride over ``total`` items, ascending, distinct.

    The phase of the stride is drawn from ``seed``, so another seed picks other ticks.
    """
    if total <= max_ticks:
        return np.arange(total)
    step = total / max_ticks  # > 1
    offset = np.random.default_rng(seed).uniform(0.0, step)
    # offset + step·(max_ticks − 1) < step·max_ticks = total, so every position is in range.
    return np.floor(offset + step * np.arange(max_ticks)).astype(np.int64)


def dataset_predictions(
    controller: Controller,
    dataset: FlightDataset | str | Path,
    episodes: Sequence[int] | None = None,
    controlled_by: str = PILOT,
    max_ticks: int = 2000,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """The pilot's commands and the controller's on the same recorded ticks.

    Ticks are those flown by ``controlled_by`` whose ``pilot_command`` is known (not NaN), in
    the episodes' order and in time order within each. When there are more than ``max_ticks``
    of them, an even stride over that sequence keeps ``max_ticks`` (its phase drawn from
    ``seed``), so each episode contributes in proportion to its ticks. The controller is
    `reset` at the start of each episode and sees its kept frames in time order; a stateful
    controller (ross2013 with optical flow) then remembers the previous *kept* frame, which is
    the previous tick only when nothing between was skipped.

    Args:
        controller: any `Controller`.
        dataset: a `FlightDataset` or its directory.
        episodes: episode ids to read, in this order (default all, ascending).
        controlled_by: ``"pilot"``, ``"agent"`` or ``"all"``.
        max_ticks: most ticks to predict on, ≥ 1.
        seed: seed of the stride's phase.

    Returns:
        labels: (K,) float64, the pilot's normalised commands (``pilot_command``).
        predictions: (K,) float64, ``controller.select_action`` on each tick's frame and state.

    Raises:
        ValueError: an unknown ``controlled_by`` or ``max_ticks`` < 1.
        OrchardNavError: an unknown episode id or a broken dataset.
    """
    if controlled_by not in CONTROLLED_BY:
        raise ValueError(f"controlled_by must be one of {CONTROLLED_BY}, got {controlled_by!r}")
    if max_ticks < 1:
        raise ValueError(f"max_ticks must be ≥ 1, got {max_ticks}")
    ds = dataset if isinstance(dataset, FlightDataset) else FlightDataset(dataset)
    who = None if controlled_by == "all" else controlled_by
    labelled: list[tuple[int, np.ndarray, np.ndarray]] = []  # (episode, ticks (K,), labels (K,))
    for eid, idx in ds.select_mask(controlled_by=who, episodes=episodes):
        labels = ds.episode_ticks(eid)["pilot_command"].to_numpy(np.float64)[idx]
        known = np.isfinite(labels)
        labelled.append((eid, idx[known], labels[known]))
    keep = even_stride(sum(len(t) for _, t, _ in labelled), max_ticks, seed)
    out_labels: list[np.ndarray] = []
    out_preds: list[float] = []
    start = 0
    for eid, ticks, labels in labelled:
        mine = keep[(keep >= start) & (keep < start + len(ticks))] - start
        start += len(ticks)
        if not len(mine):
            continue
        states = ds.states(eid)  # (N, 6) float32
        controller.reset()
        for i in ticks[mine]:
            obs = {OBS_IMAGE: ds.image(eid, int(i)), OBS_STATE: states[i]}
            out_preds.append(float(controller.select_action(obs)))
        out_labels.append(labels[mine])
    labels_all = np.concatenate(out_labels) if out_labels else np.zeros(0, np.float64)
    return labels_all, np.asarray(out_preds, dtype=np.float64)
