"""Check and calibration frames from recorded flights, at the exported camera's size
(`orchardnav export --check/--calibration`). The export itself is `orchardnav.models.onnx_export`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from orchardnav.data.reader import FlightDataset
from orchardnav.errors import OrchardNavError
from orchardnav.eval.predict import even_stride


def recorded_ticks(dataset: str | Path, n: int, frame_hw: tuple[int, int], seed: int = 0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` ticks of a dataset, an even stride over all its ticks (phase from ``seed``): uint8
    frames (n, H, W, 3) at ``frame_hw`` (resized as the dataset's frames are where they differ)
    and float32 states (n, 6)."""
    ds = FlightDataset(dataset)
    ticks = ds.ticks()
    if not len(ticks):
        raise OrchardNavError(f"{dataset}: no ticks to take frames from")
    keep = even_stride(len(ticks), n, seed)
    frames, states = [], []
    episode_states: dict[int, np.ndarray] = {}
    h, w = frame_hw
    for row in ticks.iloc[keep].itertuples():
        eid, index = int(row.episode), int(row.index)
        image = ds.image(eid, index)
        if image.shape[:2] != (h, w):
            x = torch.nn.functional.interpolate(torch.tensor(image).permute(2, 0, 1)[None].float(),
                                                size=(h, w), mode="bilinear", antialias=True)
            image = x.round().clamp(0, 255).to(torch.uint8)[0].permute(1, 2, 0).numpy()
        frames.append(image)
        if eid not in episode_states:
            episode_states[eid] = ds.states(eid)
        states.append(episode_states[eid][index])
    return np.stack(frames), np.stack(states).astype(np.float32)
