"""A risk monitor fitted to an imitation loop's policies and judged on the loop's own flights
(``orchardnav monitor fit``).

For each policy ``iter_K/policy`` of a VAE loop's workdir, `monitor_loop`

1. fits a `RiskMonitor` to it (`orchardnav.train.monitor`);
2. scores every tick of the flights of iteration K + 1 — the flights that very policy flew,
   with the pilot watching (`orchardnav.eval.monitor.score_flights`);

then, on those flights pooled, chooses the alarm on one half and judges every score on the
other (`orchardnav.eval.monitor.choose_and_judge`), and writes ``OUT/monitor`` (the last
policy's monitor, alarm set), ``OUT/monitor.json`` and ``OUT/monitor.png``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from orchardnav.data.reader import FlightDataset
from orchardnav.errors import OrchardNavError
from orchardnav.eval import risk
from orchardnav.eval.monitor import ScoredFlight, choose_and_judge, score_flights
from orchardnav.eval.plots import monitor_figure
from orchardnav.keys import PILOT
from orchardnav.models.monitor import RiskMonitor, save_monitor
from orchardnav.paths import stored_path
from orchardnav.train.monitor import fit_monitor

MONITOR_DIR = "monitor"
"""The fitted monitor's run folder inside the output folder."""
REPORT_FILE = "monitor.json"
"""The report inside the output folder."""


def loop_flights(ds: FlightDataset, iteration: int) -> list[int]:
    """Episodes of the loop's iteration ``iteration`` in which the agent flew."""
    ids = []
    for eid in ds.episode_ids:
        info = ds.episode(eid)
        if info.meta.iteration == iteration and info.n_ticks and \
                (ds.episode_ticks(eid)["controlled_by"] != PILOT).any():
            ids.append(eid)
    return ids


def monitor_loop(workdir: str | Path, out: str | Path, iterations: Sequence[int] | None = None,
                 horizon_s: float = 2.0, budget_per_100m: float = 2.0, seed: int = 0,
                 reference_size: int = 4096, knn: int = 5, progress: bool = False) -> dict[str, Any]:
    """Fit, choose and judge a monitor on a VAE loop's workdir (the module docstring).

    Each policy ``iter_K/policy`` of ``iterations`` gets its own monitor, which scores the
    flights of iteration K + 1; their flights are pooled before the split, so that the choice
    and the judgement see every take-over the loop recorded. The monitor saved is the last
    policy's, with the alarm chosen on the pool.

    Args:
        workdir: an ``orchardnav dagger`` (or reproduce's ``vae``) workdir.
        out: the output folder (made; an existing report in it is replaced).
        iterations: the policies watched (default: every one with recorded flights after it).
        horizon_s: how far ahead of a take-over a tick counts as risky, s.
        budget_per_100m: false alarms per 100 m allowed on the choice flights.
        seed: seeds the reference samples and the split.
        reference_size, knn: the ``latent`` score's (`train.monitor.fit_monitor`).
        progress: show progress bars.

    Returns:
        The report written to ``OUT/monitor.json``.
    """
    workdir, out = Path(workdir), Path(out)
    if not (workdir / "dataset").is_dir():
        raise OrchardNavError(f"{workdir}: not an imitation-loop workdir (no dataset/)")
    if horizon_s <= 0 or budget_per_100m < 0:
        raise OrchardNavError(f"need horizon_s > 0 and budget_per_100m ≥ 0, got {horizon_s}, "
                              f"{budget_per_100m}")
    ds = FlightDataset(workdir / "dataset")
    flown = {k: loop_flights(ds, k + 1) for k in range(64) if (workdir / f"iter_{k}" / "policy").is_dir()}
    if iterations is None:
        iterations = [k for k, episodes in flown.items() if episodes]
    if not iterations:
        raise OrchardNavError(f"{workdir}: no policy with recorded flights after it "
                              "(run an iteration ≥ 1)")
    flights: list[ScoredFlight] = []
    per_iteration = {}
    monitor: RiskMonitor | None = None
    for k in sorted(set(iterations)):
        policy_run = workdir / f"iter_{k}" / "policy"
        if not policy_run.is_dir():
            raise OrchardNavError(f"{policy_run}: no such policy run (iteration {k})")
        episodes = flown[k]
        if not episodes:
            raise OrchardNavError(f"{workdir}: iteration {k + 1} has no agent flights to judge "
                                  f"iter_{k}/policy on")
        monitor = fit_monitor(policy_run, reference_size, knn, seed + k, progress)
        scored = score_flights(monitor, ds, episodes, progress)
        per_iteration[k] = {"flights": len(scored),
                            "takeovers": sum(len(risk.takeover_ticks(f.pilot)) for f in scored)}
        flights += scored
    report = choose_and_judge(flights, horizon_s, budget_per_100m, seed)
    out.mkdir(parents=True, exist_ok=True)
    last = max(per_iteration)
    assert monitor is not None  # iterations is not empty
    monitor.with_alarm(report["alarm"]["score"], report["alarm"]["threshold"])
    save_monitor(monitor, out / MONITOR_DIR,
                 extra={"policy_run": stored_path(workdir / f"iter_{last}" / "policy", out / MONITOR_DIR)},
                 train={"horizon_s": horizon_s, "budget_per_100m": budget_per_100m, "seed": seed})
    report = {"workdir": str(workdir.resolve()),
              "policies": {f"iter_{k}/policy": v for k, v in per_iteration.items()}, **report}
    tmp = out / f".{REPORT_FILE}.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out / REPORT_FILE)
    monitor_figure(report, out / "monitor.png")
    return report
