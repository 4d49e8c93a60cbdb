"""Simulator speed: camera frames per second with the expert flying, physics and control included."""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from orchardnav.pilot.shared_control import SimulatedPilot
from orchardnav.sim import OrchardSim, SimConfig
from orchardnav.sim.gl import selected as gl_selected
from orchardnav.world import make_orchard


def _frames_per_s(sim: OrchardSim, pilot: SimulatedPilot, ticks: int, width: int, height: int) -> float:
    sim.reset(3, np.random.default_rng(0))
    pilot.reset()
    sim.render(width, height)  # warm-up: context and first upload
    start = time.perf_counter()
    for _ in range(ticks):
        sim.step(pilot.command(sim))
        sim.render(width, height)
    return ticks / (time.perf_counter() - start)


def bench_sim(preset: str = "mixed", ticks: int = 600, ticks_large: int = 200, seed: int = 0) -> dict:
    """Frames per second at 128×128 and 640×480 in one process, the expert in control.

    Returns:
        ``frames_per_s``, ``realtime_factor`` (at the control rate), ``frames_per_s_640x480``,
        the mean number of tree geoms drawn per frame, the machine and MuJoCo's GL backend.
    """
    spec = make_orchard(preset=preset, seed=seed)
    cfg = SimConfig()
    sim = OrchardSim(spec, cfg)
    pilot = SimulatedPilot(seed=seed, ctrl_dt=cfg.ctrl_dt)
    fps = _frames_per_s(sim, pilot, ticks, cfg.image_width, cfg.image_height)
    fps_large = _frames_per_s(sim, pilot, ticks_large, 640, 480)
    drawn = sim.camera().drawn
    start = time.perf_counter()
    for _ in range(ticks):
        sim.step(0.0)
    physics_only = ticks / (time.perf_counter() - start)
    sim.close()
    return {
        "frames_per_s": round(fps, 1),
        "realtime_factor": round(fps / cfg.ctrl_hz, 2),
        "frames_per_s_640x480": round(fps_large, 1),
        "ticks_per_s_physics_only": round(physics_only, 1),
        "preset": preset,
        "tree_geoms": sum(1 + len(t.canopies) + len(t.branches) for t in spec.trees),
        "tree_geoms_drawn_last_frame": drawn,
        "ctrl_hz": cfg.ctrl_hz,
        "physics_hz": cfg.physics_hz,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "gl_backend": gl_selected().backend,
    }
