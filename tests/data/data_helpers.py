"""Helpers for the data tests: frames, small recordings, flights in the authors' layout."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from PIL import Image

from orchardnav.data import EpisodeMeta, Recorder
from orchardnav.keys import AGENT, PILOT
from orchardnav.tick import Tick
from orchardnav.world.conditions import FlightConditions

NEPTUNE_COLUMNS = [
    "time", "utm_pos_x", "utm_pos_y", "heading", "odom_pos_x", "odom_pos_y", "odom_pos_z",
    "odom_rel_height", "roll_rad", "pitch_rad", "yaw_rad", "body_linear_x", "body_linear_y",
    "body_linear_z", "body_angular_x", "body_angular_y", "body_angular_z", "control_cmd",
    "ai_mode",
]


def frame(k: int, h: int = 48, w: int = 64) -> np.ndarray:
    """A deterministic test frame: left half bright, a stripe that moves with k."""
    img = np.zeros((h, w, 3), np.uint8)
    img[:, : w // 2] = (200, 180, 160)
    img[:, (k * 3) % w] = (0, 255, 0)
    img[..., 2] = np.uint8(k % 256)
    return img


def record(root: Path, episodes: int = 2, ticks: int = 10, codec: str = "raw",
           tags: tuple[str, ...] = ("demo",)) -> None:
    """Record ``episodes`` episodes of ``ticks`` ticks; odd ticks are the pilot's."""
    with Recorder(root, codec=codec) as rec:
        for e in range(episodes):
            rec.begin_episode(EpisodeMeta(source="sim", conditions=FlightConditions(row=e), iteration=e,
                                          tags=tags, seed=e, config={"e": e}))
            for i in range(ticks):
                state = np.arange(6, dtype=np.float32) + i
                rec.append(Tick(timestamp=i / 30, image=frame(i), state=state,
                                command=0.1 * i - 0.4, controlled_by=PILOT if i % 2 else AGENT,
                                pilot_command=0.05 * i, iteration=e))
            rec.end_episode(extra={"outcome": "end_of_row", "distance_m": 10.0 + e})


def write_flight(folder: Path, n: int = 6, ai: list[bool] | None = None,
                 cmd: float = 0.5, size: tuple[int, int] = (64, 48)) -> None:
    """A flight in the authors' layout: ``color/0000000.png`` … and ``states.csv``."""
    (folder / "color").mkdir(parents=True)
    ai = ai if ai is not None else [i % 2 == 0 for i in range(n)]
    for i in range(n):
        Image.fromarray(frame(i, size[1], size[0])).save(folder / "color" / f"{i:07d}.png")
    with open(folder / "states.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(NEPTUNE_COLUMNS)
        for i in range(n):
            row = {c: float(k) + 0.01 * i for k, c in enumerate(NEPTUNE_COLUMNS)}
            row["time"] = 100.0 + i / 15
            row["control_cmd"] = cmd
            w.writerow([row[c] for c in NEPTUNE_COLUMNS[:-1]] + [str(ai[i])])
