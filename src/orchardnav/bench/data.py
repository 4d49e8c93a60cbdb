"""Flight-dataset benchmark: recorder ticks/s at 640×480, loader samples/s at 128×128."""

from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.data.reader import FlightDataset
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.data.torch import AugmentingCollate, Demonstrations
from orchardnav.keys import AGENT, PILOT
from orchardnav.tick import Tick


def synthetic_frames(n: int, height: int, width: int, seed: int) -> np.ndarray:
    """Camera-like frames: a sky/ground split, tree-trunk stripes drifting, sensor noise.

    Returns:
        uint8 (n, height, width, 3).
    """
    rng = np.random.default_rng(seed)
    y = np.linspace(0.0, 1.0, height)[:, None]
    x = np.linspace(0.0, 1.0, width)[None, :]
    frames = np.empty((n, height, width, 3), np.uint8)
    for k in range(n):
        stripes = 0.5 + 0.5 * np.sin(2 * np.pi * (6 * x + 0.01 * k))
        base = np.where(y < 0.45, 0.75, 0.35 * stripes + 0.2)
        img = np.stack([base * 0.8, base, base * 0.6], axis=-1) * 255
        img += rng.normal(0.0, 6.0, img.shape)
        frames[k] = np.clip(img, 0, 255).astype(np.uint8)
    return frames


def _record(root: Path, n_ticks: int, frames: np.ndarray, seed: int, episodes: int) -> list:
    rng = np.random.default_rng(seed)
    times = []
    with Recorder(root) as rec:
        for e in range(episodes):
            rec.begin_episode(EpisodeMeta(source="bench", seed=seed, iteration=e % 3))
            for i in range(n_ticks):
                state = rng.normal(0.0, 0.1, 6).astype(np.float32)
                by = PILOT if (i // 30) % 2 else AGENT
                cmd = float(np.tanh(rng.normal()))
                t0 = time.perf_counter()
                rec.append(Tick(timestamp=i / 30.0, image=frames[i % len(frames)],
                                state=state, command=cmd, controlled_by=by, pilot_command=cmd))
                times.append(time.perf_counter() - t0)
            rec.end_episode(extra={"outcome": "bench"})
    return times


def _loader_rate(loader: DataLoader, n_samples: int, aug: Any) -> float:
    it = iter(loader)
    next(it)  # warm-up: workers started, first batch made
    done, t0 = 0, time.perf_counter()
    while done < n_samples:
        try:
            batch = next(it)
        except StopIteration:
            it = iter(loader)
            continue
        if aug is not None:
            aug(batch)
        done += batch.image.shape[0]
    return done / (time.perf_counter() - t0)


def bench_data(
    record_ticks: int = 300,
    loader_samples: int = 6144,
    batch_size: int = 128,
    size: int = 128,
    seed: int = 0,
    workdir: str | Path | None = None,
) -> dict[str, Any]:
    """Time the recorder and the training loader.

    The recorder writes ``record_ticks`` 640×480 frames (JPEG) in each of two episodes on
    one core; the loader reads 128×128 demonstrations from the resized cache with batched
    augmentation, (a) augmenting in the main process behind one loading worker and (b)
    augmenting inside two workers (``AugmentingCollate``). Torch uses one thread per
    process: on a shared 2-core machine more threads only contend.

    Returns:
        A flat dict of the measurements (rates in ticks/s and samples/s, times in ms).
    """
    torch.set_num_threads(1)
    frames = synthetic_frames(60, 480, 640, seed)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        root = Path(tmp) / "ds"
        times = np.asarray(_record(root, record_ticks, frames, seed, episodes=2))
        ds = FlightDataset(root)
        t0 = time.perf_counter()
        demos = Demonstrations(ds, size=size, controlled_by=None, progress=False)
        cache_s = time.perf_counter() - t0
        cfg = AugmentConfig()
        gen = torch.Generator().manual_seed(seed)

        def aug_main(batch: Any) -> None:
            augment_batch(batch.image, batch.state, batch.command, cfg, gen)

        main = DataLoader(demos, batch_size=batch_size, shuffle=True, num_workers=1,
                          drop_last=True, persistent_workers=True,
                          generator=torch.Generator().manual_seed(seed))
        rate_main = _loader_rate(main, loader_samples, aug_main)
        del main
        workers = DataLoader(demos, batch_size=batch_size, shuffle=True, num_workers=2,
                             drop_last=True, persistent_workers=True,
                             collate_fn=AugmentingCollate(cfg, seed),
                             generator=torch.Generator().manual_seed(seed))
        rate_workers = _loader_rate(workers, loader_samples, None)
        del workers
        bytes_per_tick = sum(
            (root / "frames" / f).stat().st_size for f in os.listdir(root / "frames")
        ) / len(times)
    return {
        "recorder_ticks_per_s": round(float(len(times) / times.sum()), 1),
        "recorder_tick_ms_mean": round(float(times.mean() * 1e3), 3),
        "recorder_tick_ms_p99": round(float(np.percentile(times, 99) * 1e3), 3),
        "recorder_keeps_up_30hz": bool(np.percentile(times, 99) < 1.0 / 30.0),
        "recorder_frame": "640x480 jpeg q95",
        "recorder_kb_per_tick": round(bytes_per_tick / 1024, 1),
        "cache_build_frames_per_s": round(len(demos) / cache_s, 1) if cache_s > 0 else math.inf,
        "loader_samples_per_s_aug_main": round(rate_main, 1),
        "loader_samples_per_s_aug_in_workers": round(rate_workers, 1),
        "loader_samples_per_s": round(max(rate_main, rate_workers), 1),
        "loader_size": size,
        "loader_batch_size": batch_size,
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }
