"""The simulated pilot alone, on one row of each preset: what `orchardnav sim expert` writes."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np

from orchardnav.config import to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.pilot.shared_control import SimulatedPilot, fly
from orchardnav.progress import progress_bar
from orchardnav.sim.config import SimConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.tick import Tick
from orchardnav.world import FlightConditions, Track, save_map

log_ = logging.getLogger(__name__)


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
    conditions: FlightConditions | None = None,
    seed: int = 0,
    n_frames: int = 8,
    sim_config: SimConfig | None = None,
) -> dict[str, Any]:
    """Fly one row of each preset with the pilot in control; write strips, maps and a summary.

    Args:
        out: folder for ``<preset>_frames.png``, ``<preset>_map.png`` and ``summary.json``.
        presets: orchard presets, one flight each.
        conditions: the flights' conditions (row, season, light, …); ``preset`` is replaced by
            each of ``presets``. Default: row 3 of each at noon, sunny.
        seed: seeds each flight (start offset, gusts) and the pilot.
        n_frames: camera frames in each strip, ≥ 1.
        sim_config: the simulated drone and camera (default 128×128).

    Returns:
        The summary (also written to ``out/summary.json``).
    """
    if n_frames < 1:
        raise OrchardNavError(f"frames must be ≥ 1, got {n_frames}")
    if not presets:
        raise OrchardNavError("presets: name at least one")
    base = conditions if conditions is not None else FlightConditions(row=3)
    try:
        flights = [base.replace(preset=p) for p in presets]
    except (ValueError, OrchardNavError) as exc:
        raise OrchardNavError(f"sim expert: {exc}") from exc
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shared = {k: v for k, v in to_dict(base).items() if k != "preset"}  # a flight's preset is its key
    summary: dict[str, Any] = {"row": base.row, "seed": seed, "conditions": shared, "flights": {}}
    cfg = sim_config or SimConfig()
    for cond in progress_bar(flights, desc="flying", unit="row"):
        env = OrchardRowEnv(sim_config=cfg, conditions=cond)
        ticks: list[Tick] = []
        log = fly(env, None, SimulatedPilot(seed=seed, ctrl_dt=cfg.ctrl_dt), seed=seed, on_tick=ticks.append)
        picks = np.linspace(0, len(ticks) - 1, n_frames).astype(int)
        strip = out / f"{cond.preset}_frames.png"
        iio.imwrite(strip, frame_strip([ticks[i].image for i in picks]))
        assert env.sim is not None
        map_png = save_map(
            env.sim.spec,
            out / f"{cond.preset}_map.png",
            [Track(log.xy_world, log.pilot, "pilot", "x" if log.outcome == "collision" else "")],
            lanes=[cond.row],
        )
        env.close()
        summary["flights"][cond.preset] = {**log.summary(), "strip": str(strip), "map": str(map_png)}
        log_.info("%s: %s after %.1f m", cond.preset, log.outcome, log.distance)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
