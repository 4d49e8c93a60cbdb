"""The simulated pilot alone, on one row of each preset: what `orchardnav sim expert` writes."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np

from orchardnav.pilot.shared_control import SimulatedPilot, fly
from orchardnav.progress import progress_bar
from orchardnav.sim import SimConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.world import Track, save_map


def frame_strip(frames: Sequence[np.ndarray], scale: int = 2) -> np.ndarray:
    """Frames side by side, each enlarged ``scale`` times: uint8 (H·s, N·W·s, 3)."""
    big = [np.kron(f, np.ones((scale, scale, 1), dtype=np.uint8)) for f in frames]
    gap = np.full((big[0].shape[0], 4, 3), 255, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for f in big:
        parts += [f, gap]
    return np.concatenate(parts[:-1], axis=1)


def fly_presets(
    out: Path,
    presets: Sequence[str],
    row: int = 3,
    season: str | None = None,
    time_of_day: str = "noon",
    weather: str = "sunny",
    seed: int = 0,
    n_frames: int = 8,
) -> dict[str, Any]:
    """Fly one row of each preset with the pilot in control; write strips, maps and a summary.

    Returns the summary (also written to ``out/summary.json``).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"row": row, "seed": seed, "flights": {}}
    for preset in progress_bar(presets, desc="flying", unit="row"):
        env = OrchardRowEnv(
            preset=preset,
            season=season,
            time_of_day=time_of_day,
            weather=weather,
            orchard_seed=seed,
            sim_config=SimConfig(),
        )
        ticks: list[dict[str, Any]] = []
        log = fly(env, None, SimulatedPilot(seed=seed), seed=seed, options={"row": row}, on_tick=ticks.append)
        picks = np.linspace(0, len(ticks) - 1, n_frames).astype(int)
        strip = out / f"{preset}_frames.png"
        iio.imwrite(strip, frame_strip([ticks[i]["image"] for i in picks]))
        assert env.sim is not None
        map_png = save_map(
            env.sim.spec,
            out / f"{preset}_map.png",
            [Track(log.xy, log.pilot, "pilot", "x" if log.outcome == "collision" else "")],
            lanes=[row],
        )
        env.close()
        summary["flights"][preset] = {**log.summary(), "strip": str(strip), "map": str(map_png)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
