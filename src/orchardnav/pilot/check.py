"""The expert's step responses: how it recovers from a heading or a sideways disturbance.

The simulated pilot flies a straight lane with no trees in it (a preset's lane, trees left out)
under the flights' gusts and airframe imbalance. After it has flown straight for a while, the
drone is turned by a heading step (nose and velocity together, as `OrchardSim.reset` starts a
flight) or moved sideways by a lateral step, and the recovery is measured: the overshoot past
the lane's direction or centre line, and the settling time, after which the error stays inside
a band until the end of the window. In gusts, each stepped flight has an unstepped twin of the
same seed (the same gusts, imbalance and noise, drawn tick by tick from the flight's generator)
and the response is the stepped flight's error less the twin's: the step's own recovery, not
the pilot's holding of the line in the gusts that follow. The hover's drift is the horizontal
distance the drone wanders in a hover (zero command, zero forward speed) over the hover's duration.

World ENU (x along the row, y left), angles in rad inside, degrees in the results.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.pilot.check_config import CASES, StepCheckConfig
from orchardnav.pilot.expert import Expert, ExpertConfig
from orchardnav.sim import constants as C
from orchardnav.sim.config import SimConfig
from orchardnav.sim.control import euler_to_quat, quat_to_euler
from orchardnav.sim.disturbances import DisturbanceConfig
from orchardnav.sim.flight import OrchardSim
from orchardnav.world.generate import make_orchard
from orchardnav.world.spec import OrchardSpec


def overshoot(error: np.ndarray, step: float) -> float:
    """How far ``error`` (N,) goes past zero on the far side from ``step``, in its units (≥ 0)."""
    if len(error) == 0 or step == 0:
        return 0.0
    return float(max(0.0, -float(np.min(np.sign(step) * error))))


def settling_time(t: np.ndarray, error: np.ndarray, band: float) -> float | None:
    """Time from ``t[0]`` after which ``|error|`` stays ≤ ``band`` to the end, s; None: it never does.

    Args:
        t: (N,) times, s, increasing.  error: (N,) the error at each.  band: > 0.
    """
    outside = np.flatnonzero(np.abs(error) > band)
    if len(outside) == 0:
        return 0.0
    last = int(outside[-1])
    if last == len(error) - 1:
        return None
    return float(t[last + 1] - t[0])


def open_lane(preset: str = "mixed", row_length: float = 40.0) -> OrchardSpec:
    """A preset's orchard with every tree left out: a straight lane of its row spacing, m."""
    spec = make_orchard(preset=preset, seed=0, row_length=row_length)
    return dataclasses.replace(spec, trees=())


def _kick(sim: OrchardSim, yaw_step: float, lateral_step: float) -> None:
    """Turn the drone's nose and velocity by ``yaw_step`` rad and move it ``lateral_step`` m left."""
    d = sim.data
    roll, pitch, yaw = quat_to_euler(d.qpos[3:7])
    d.qpos[3:7] = euler_to_quat(roll, pitch, yaw + yaw_step)
    c, s = math.cos(yaw_step), math.sin(yaw_step)
    vx, vy = float(d.qvel[0]), float(d.qvel[1])
    d.qvel[0], d.qvel[1] = c * vx - s * vy, s * vx + c * vy
    d.qpos[1] += lateral_step
    mujoco.mj_forward(sim.model, d)


def _pilot_command(sim: OrchardSim, expert: Expert) -> float:
    """The expert's command this tick, read as `SimulatedPilot.command` reads it (no stick noise)."""
    v = sim.lane_view()
    return expert.act(v.pos, v.vel_world, v.yaw, v.circles, sim.lane_y, sim.spec.row_spacing / 2,
                      C.COLLISION_RADIUS)


def _fly(sim: OrchardSim, expert: Expert, speed: float, case: str, cfg: StepCheckConfig, seed: int,
         step: bool) -> tuple[np.ndarray, np.ndarray]:
    """One flight of `fly_step`: (t, error) after the step's time, the step given or not."""
    sim.reset(0, np.random.default_rng(seed), speed=speed, lateral_jitter=0.0, yaw_jitter=0.0)
    expert.reset()
    for _ in range(round(cfg.lead_s * sim.cfg.ctrl_hz)):
        sim.step(_pilot_command(sim, expert))
    if step and case == "heading":
        _kick(sim, math.radians(cfg.heading_step_deg), 0.0)
    elif step:
        _kick(sim, 0.0, cfg.lateral_step)
    ts, errs = [], []
    t0 = sim.time
    for _ in range(round(cfg.window_s * sim.cfg.ctrl_hz) + 1):
        rs = sim.row_state()
        ts.append(sim.time - t0)
        errs.append(math.degrees(rs.heading_error) if case == "heading" else rs.lateral_offset)
        sim.step(_pilot_command(sim, expert))
    if sim.collided:
        raise OrchardNavError(f"the {case} step at {speed} m/s (seed {seed}) touched the ground or a "
                              f"lane edge: the open lane is too narrow for it")
    return np.array(ts), np.array(errs)


def fly_step(
    sim: OrchardSim, expert: Expert, speed: float, case: str, cfg: StepCheckConfig, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step response: (t (N,) s from the step, response (N,), raw error (N,)) — the heading
    error in degrees for ``case`` ``heading``, the lateral offset from the centre line in m for
    ``lateral``. The response is the raw error less that of the unstepped twin flight of the
    same seed when ``cfg.gusts`` (in still air the twin's error is nil: the raw error)."""
    if case not in CASES:
        raise OrchardNavError(f"step case {case!r} unknown; expected one of {CASES}")
    t, raw = _fly(sim, expert, speed, case, cfg, seed, step=True)
    if not cfg.gusts:
        return t, raw, raw
    _, twin = _fly(sim, expert, speed, case, cfg, seed, step=False)
    return t, raw - twin, raw


def hover_drift(sim: OrchardSim, cfg: StepCheckConfig, seed: int, settle_s: float = 2.0) -> float:
    """Horizontal drift in a hover at zero command and zero forward speed, m/s (the distance
    wandered over ``cfg.hover_s`` after ``settle_s`` of settling, divided by ``cfg.hover_s``)."""
    sim.reset(0, np.random.default_rng(seed), speed=0.0, lateral_jitter=0.0, yaw_jitter=0.0)
    for _ in range(round(settle_s * sim.cfg.ctrl_hz)):
        sim.step(0.0)
    start = sim.drone_state().pos[:2].copy()
    for _ in range(round(cfg.hover_s * sim.cfg.ctrl_hz)):
        sim.step(0.0)
    return float(np.hypot(*(sim.drone_state().pos[:2] - start)) / cfg.hover_s)


def run_check(
    cfg: StepCheckConfig | None = None,
    expert_cfg: ExpertConfig | None = None,
    sim_config: SimConfig | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Fly every step at every speed on seeds ``seed`` … ``seed + n_seeds − 1`` and the hovers.

    Returns:
        The results as plain data: per case and speed the worst overshoot (``overshoot_deg`` or
        ``overshoot_m``) and settling time (``settling_s``, None where a flight never settled)
        over the seeds, the hovers' worst ``hover_drift_mps``, the requirements, ``passed``,
        the ``failures`` in words, and under ``traces`` every flight's t, ``error`` (the
        response) and ``raw`` (the stepped flight's own error) for the plot.
    """
    cfg = cfg or StepCheckConfig()
    base = sim_config or SimConfig()
    dist = base.disturbances if cfg.gusts else DisturbanceConfig.off()
    sim_cfg = dataclasses.replace(base, disturbances=dist, max_time_s=None)
    longest = max(cfg.speeds) * (cfg.lead_s + cfg.window_s) + 10.0
    spec = open_lane(cfg.preset, row_length=max(40.0, longest))
    sim = OrchardSim(spec, sim_cfg)
    expert = Expert(expert_cfg, sim_cfg.ctrl_dt)
    seeds = list(range(seed, seed + cfg.n_seeds))
    req = cfg.required
    steps = {"heading": cfg.heading_step_deg, "lateral": cfg.lateral_step}
    bands = {"heading": cfg.heading_band_deg, "lateral": cfg.lateral_band}
    unit = {"heading": "deg", "lateral": "m"}
    limits = {"heading": req.max_heading_overshoot_deg, "lateral": req.max_lateral_overshoot}
    out: dict[str, Any] = {
        "seeds": seeds, "gusts": cfg.gusts, "preset": cfg.preset, "row_spacing_m": spec.row_spacing,
        "steps": {"heading_deg": cfg.heading_step_deg, "lateral_m": cfg.lateral_step},
        "bands": {"heading_deg": cfg.heading_band_deg, "lateral_m": cfg.lateral_band},
        "window_s": cfg.window_s, "required": dataclasses.asdict(req),
    }
    failures: list[str] = []
    traces: dict[str, Any] = {}
    try:
        for case in CASES:
            if steps[case] == 0:
                continue
            out[case], traces[case] = {}, {}
            for speed in cfg.speeds:
                over, settle, runs = [], [], []
                for s in seeds:
                    t, e, raw = fly_step(sim, expert, speed, case, cfg, s)
                    over.append(overshoot(e, steps[case]))
                    settle.append(settling_time(t, e, bands[case]))
                    runs.append({"seed": s, "t": np.round(t, 4).tolist(), "error": np.round(e, 5).tolist(),
                                 "raw": np.round(raw, 5).tolist()})
                worst_settle = None if None in settle else max(settle)  # type: ignore[type-var]
                key = f"{speed:g}"
                out[case][key] = {
                    f"overshoot_{unit[case]}": round(max(over), 4),
                    "settling_s": None if worst_settle is None else round(worst_settle, 3),
                    "per_seed": [{"seed": s, f"overshoot_{unit[case]}": round(o, 4),
                                  "settling_s": None if st is None else round(st, 3)}
                                 for s, o, st in zip(seeds, over, settle, strict=True)],
                }
                traces[case][key] = runs
                if max(over) > limits[case]:
                    failures.append(f"{case} step at {key} m/s: overshoot {max(over):.3g} {unit[case]} > "
                                    f"{limits[case]:g}")
                if worst_settle is None or worst_settle > req.max_settling_s:
                    got = "never" if worst_settle is None else f"{worst_settle:.2f} s"
                    failures.append(f"{case} step at {key} m/s: settled {got} > {req.max_settling_s:g} s")
        drifts = [hover_drift(sim, cfg, s) for s in seeds]
    finally:
        sim.close()
    out["hover_drift_mps"] = round(max(drifts), 4)
    out["hover_per_seed"] = [{"seed": s, "drift_mps": round(d, 4)}
                             for s, d in zip(seeds, drifts, strict=True)]
    if max(drifts) > req.max_hover_drift:
        failures.append(f"hover drift {max(drifts):.3g} m/s > {req.max_hover_drift:g}")
    out["passed"] = not failures
    out["failures"] = failures
    out["traces"] = traces
    return out


def plot_check(check_json: str | Path, path: str | Path) -> Path:
    """Draw the step responses saved in ``check_json`` (`run_check`'s result) to a PNG at ``path``,
    atomically (a reader sees the old figure or the new one); returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    doc = json.loads(Path(check_json).read_text())
    cases = [c for c in CASES if c in doc["traces"]]
    fig, axes = plt.subplots(len(cases), 1, figsize=(7.5, 3.0 * len(cases)), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    req = doc["required"]
    for ax, case in zip(axes[:, 0], cases, strict=True):
        band = doc["bands"]["heading_deg" if case == "heading" else "lateral_m"]
        unit = "°" if case == "heading" else " m"
        ax.axhspan(-band, band, color="0.9", zorder=0, label=f"±{band:g}{unit}")
        ax.axvline(req["max_settling_s"], color="0.5", ls=":", lw=1)
        for i, (speed, runs) in enumerate(doc["traces"][case].items()):
            res = doc[case][speed]
            over = res["overshoot_deg" if case == "heading" else "overshoot_m"]
            settle = "never" if res["settling_s"] is None else f"{res['settling_s']:.2f} s"
            label = f"{speed} m/s: overshoot {over:.3g}{unit}, settled {settle}"
            for k, run in enumerate(runs):
                ax.plot(run["t"], run["error"], color=colors[i % len(colors)], lw=1.2, alpha=0.8,
                        label=label if k == 0 else None)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("time after the step (s)")
        ax.set_ylabel("heading error (°)" if case == "heading" else "lateral offset (m)")
        step = doc["steps"]["heading_deg" if case == "heading" else "lateral_m"]
        ax.set_title(f"{case} step of {step:g}{unit}", fontsize=10)
        ax.legend(fontsize=7, loc="upper right")
    wind = "gusts on" if doc["gusts"] else "still air"
    fig.suptitle(f"The expert's step responses ({wind}, seeds {doc['seeds'][0]}–{doc['seeds'][-1]}); "
                 f"hover drift {doc['hover_drift_mps']:.3g} m/s", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path
