"""Beyond the paper, per seed of a reproduction: the risk monitor fitted to the VAE loop's
policies and judged on its flights (`orchardnav.imitation.monitor`), pooled over the seeds into
``report.json``'s ``beyond``.

`write_monitor` writes ``W/seed_S/monitor/`` (``monitor.json``, ``monitor.png``, the monitor)
once per seed, after the seed is done, so a seed finished before it existed gets it on a rerun.
A loop whose flights cannot judge a monitor (too few take-overs, as in the tiny profile) gets a
``monitor.json`` that says why instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.eval.metrics import sample_summary
from orchardnav.imitation.loop import write_json
from orchardnav.imitation.monitor import REPORT_FILE, monitor_loop
from orchardnav.models.monitor import SCORES
from orchardnav.report.run import read_json, seed_dir, timed

MONITOR_DIR = "monitor"
"""``W/seed_S/monitor/``: the seed's risk monitor and its report."""


def write_monitor(workdir: str | Path, seed: int, progress: bool = False) -> Path:
    """``W/seed_S/monitor/monitor.json``: `monitor_loop` on the seed's VAE loop, once (its wall
    time under ``risk monitor`` in ``timings.json``); ``{"error": why}`` when it cannot judge."""
    here = seed_dir(Path(workdir), seed)
    out = here / MONITOR_DIR
    path = out / REPORT_FILE
    if not path.is_file():
        with timed(here, "risk monitor"):
            try:
                monitor_loop(here / "vae", out, seed=seed, progress=progress)
            except OrchardNavError as exc:
                out.mkdir(parents=True, exist_ok=True)
                write_json(path, {"error": str(exc)})
    return path


def _held_out(reports: list[dict[str, Any]], score: str, key: str) -> list[float]:
    values = [r["scores"][score]["held_out"][key] for r in reports]
    return [float(v) for v in values if v is not None]


def pooled_monitor(workdir: Path, seeds: list[int]) -> dict[str, Any] | None:
    """The seeds' monitor reports: per score, `sample_summary` over the seeds of the held-out
    AUC, the share of take-overs foretold, the median lead time (s) and the false alarms per
    100 m; the alarm each seed chose; ``errors`` of the seeds that could not judge one. None
    unless every seed has a report."""
    paths = [seed_dir(workdir, s) / MONITOR_DIR / REPORT_FILE for s in seeds]
    if not paths or not all(p.is_file() for p in paths):
        return None
    docs = [read_json(p) for p in paths]
    reports = [d for d in docs if "error" not in d]
    errors = {str(s): d["error"] for s, d in zip(seeds, docs, strict=True) if "error" in d}
    if not reports:
        return {"scores": None, "alarms": [], "errors": errors}
    scores = {
        s: {key: sample_summary(_held_out(reports, s, key)) for key in
            ("auc", "foretold_fraction", "lead_time_s_median", "false_alarms_per_100m")}
        for s in SCORES
    }
    takeovers = [r["scores"][SCORES[0]]["held_out"]["takeovers"] for r in reports]
    return {"scores": scores, "alarms": [r["alarm"] for r in reports],
            "held_out_takeovers": [int(t) for t in takeovers],
            "horizon_s": float(np.mean([r["horizon_s"] for r in reports])),
            "false_alarm_budget_per_100m": reports[0]["false_alarm_budget_per_100m"],
            "errors": errors}
