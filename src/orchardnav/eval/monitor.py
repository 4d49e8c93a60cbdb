"""A risk monitor judged on recorded flights, and flown beside the policy to alert the pilot.

* `score_flights`: every tick of recorded flights scored by a `RiskMonitor`, with each score
  of `orchardnav.models.monitor.SCORES`;
* `choose_and_judge`: the flights split in two halves by a seeded draw; on the *choice* half
  each score gets the lowest threshold within a false-alarm budget, and the score of the
  highest AUC raises the alarm; the *held-out* half judges every score at its threshold
  (`orchardnav.eval.risk`: AUC, ROC, share of take-overs foretold, lead time, false alarms per
  100 m);
* `assist_check`: the same flights flown twice, the pilot unassisted and alerted by the
  monitor (``orchardnav monitor assist``).

Fitting the monitor to a loop's policies and judging it on the loop's flights is
`orchardnav.imitation.monitor` (``orchardnav monitor fit``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from orchardnav.data.cache import FrameCache
from orchardnav.data.reader import FlightDataset
from orchardnav.errors import OrchardNavError
from orchardnav.eval import risk
from orchardnav.keys import PILOT, STATE_NAMES
from orchardnav.models.monitor import SCORES, YAW_RATE, RiskMonitor, turn_scores
from orchardnav.models.vae import to_model_range
from orchardnav.progress import progress_bar

SCORE_BATCH = 256
"""Frames scored at once."""
FRAME_SCORES: tuple[str, ...] = tuple(s for s in SCORES if s != "turn")
"""The scores taken batch by batch; ``turn`` integrates over the whole flight instead."""


@dataclass(frozen=True)
class ScoredFlight:
    """One recorded flight's ticks, scored."""

    episode: int
    """Episode id in the dataset."""
    scores: dict[str, np.ndarray]
    """``{score: (N,)}`` for each of `SCORES`."""
    pilot: np.ndarray
    """(N,) True where the pilot flew."""
    dt: float
    """Control period, s."""
    agent_distance_m: float
    """Distance the agent flew forward, m (Σ body_vx · dt over its ticks)."""


def score_flights(monitor: RiskMonitor, ds: FlightDataset, episodes: Sequence[int],
                  progress: bool = False) -> list[ScoredFlight]:
    """Every tick of ``episodes`` scored by ``monitor`` (frames resized as for training)."""
    cache = FrameCache(ds, size=monitor.cfg.vae.image_size, progress=progress)
    cache.ensure(list(episodes))
    out = []
    for eid in progress_bar(list(episodes), desc="scoring flights", disable=not progress):
        df = ds.episode_ticks(eid)
        frames = cache.frames(eid)  # (N, 3, S, S) uint8
        states = torch.tensor(df[list(STATE_NAMES)].to_numpy(np.float32))
        parts: dict[str, list[np.ndarray]] = {s: [] for s in FRAME_SCORES}
        for a in range(0, len(df), SCORE_BATCH):
            x = to_model_range(torch.from_numpy(np.array(frames[a:a + SCORE_BATCH])))
            got = monitor.scores(x, states[a:a + SCORE_BATCH], FRAME_SCORES)
            for s in FRAME_SCORES:
                parts[s].append(got[s].numpy().astype(np.float64))
        pilot = (df["controlled_by"] == PILOT).to_numpy()
        t = df["timestamp"].to_numpy(np.float64)
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        dist = float(np.sum(np.abs(df["body_vx"].to_numpy(np.float64))[~pilot]) * dt)
        scores = {s: np.concatenate(parts[s]) for s in FRAME_SCORES}
        scores["turn"] = turn_scores(states[:, YAW_RATE].double().numpy(), monitor.cfg.turn_window,
                                     monitor.cfg.tick_s)  # over the whole flight, not per batch
        out.append(ScoredFlight(int(eid), {s: scores[s] for s in SCORES}, pilot, dt, dist))
    return out


def judge(flights: Sequence[ScoredFlight], score: str, threshold: float, horizon: int) -> dict[str, Any]:
    """One score on ``flights``: AUC, ROC and the alarm at ``threshold`` (`risk.alarm_summary`)."""
    values = np.concatenate([f.scores[score] for f in flights])
    labels = np.concatenate([risk.risk_labels(f.pilot, horizon) for f in flights])
    counts = [risk.alarm_counts(f.scores[score], f.pilot, threshold, horizon, f.dt,
                                f.agent_distance_m) for f in flights]
    return {"auc": risk.roc_auc(values, labels), "roc": risk.roc_curve(values, labels),
            "threshold": threshold, "positive_ticks": int(np.sum(labels == 1)),
            "negative_ticks": int(np.sum(labels == 0)), **risk.alarm_summary(counts)}


def choose_and_judge(flights: Sequence[ScoredFlight], horizon_s: float, budget_per_100m: float,
                     seed: int) -> dict[str, Any]:
    """Split ``flights`` in halves (seeded), choose each score's threshold and the alarm's
    score on the first, judge every score on the second (module docstring, step 3)."""
    if len(flights) < 2:
        raise OrchardNavError(f"need at least 2 recorded flights to choose and judge a monitor, "
                              f"got {len(flights)}")
    dt = float(np.median([f.dt for f in flights]))
    horizon = max(1, round(horizon_s / dt))
    order = np.random.default_rng(seed).permutation(len(flights))
    half = len(flights) // 2
    choice = [flights[i] for i in sorted(order[:half])]
    held_out = [flights[i] for i in sorted(order[half:])]
    scores: dict[str, Any] = {}
    for s in SCORES:
        t = risk.threshold_for_false_alarms([f.scores[s] for f in choice], [f.pilot for f in choice],
                                            [f.agent_distance_m for f in choice], horizon,
                                            budget_per_100m)
        chosen = judge(choice, s, t, horizon)
        scores[s] = {"choice": {"auc": chosen["auc"],
                                "false_alarms_per_100m": chosen["false_alarms_per_100m"]},
                     "held_out": judge(held_out, s, t, horizon)}
    ranked = [s for s in SCORES if scores[s]["choice"]["auc"] is not None]
    if not ranked:
        raise OrchardNavError("the choice flights need agent ticks both near a take-over and far "
                              "from one to choose a score on (fly more flights, or change --horizon-s)")
    best = max(ranked, key=lambda s: scores[s]["choice"]["auc"])
    return {"horizon_s": horizon * dt, "horizon_ticks": horizon, "dt_s": dt,
            "false_alarm_budget_per_100m": budget_per_100m, "seed": seed,
            "choice_episodes": [f.episode for f in choice],
            "held_out_episodes": [f.episode for f in held_out],
            "alarm": {"score": best, "threshold": scores[best]["held_out"]["threshold"]},
            "scores": scores}


def assist_arm(doc: dict[str, Any]) -> dict[str, Any]:
    """One arm of `assist_check` from its `evaluate` document: collisions, pilot ticks,
    take-overs, alarms and the spread of the pilot's reactions, over its flights."""
    flights = doc["flights"]
    reactions = [t["reaction_s"] for f in flights for t in f["takeovers"] if t.get("reaction_s") is not None]
    return {
        "flights": len(flights),
        "collisions": sum(f["outcome"] == "collision" for f in flights),
        "pilot_ticks": sum(int(f["pilot_ticks"]) for f in flights),
        "ticks": sum(int(f["ticks"]) for f in flights),
        "takeovers": sum(int(f["interventions"]) for f in flights),
        "alarms": sum(int(f.get("alarms", 0)) for f in flights),
        "intervention_rate": doc["rollouts"]["intervention_rate"],
        "reaction_s_mean": float(np.mean(reactions)) if reactions else None,
        "reaction_s_std": float(np.std(reactions)) if reactions else None,
        "pilot_ticks_per_flight": [int(f["pilot_ticks"]) for f in flights],
    }


def assist_check(controller: str | Path, monitor_run: str | Path, out: str | Path,
                 conditions: Any = None, rows: Sequence[int] = (6, 7), flights_per_row: int = 4,
                 seed: int = 0, rollout: Any = None, workers: Any = None,
                 progress: bool = False) -> dict[str, Any]:
    """The same flights flown twice, the pilot unassisted (``OUT/without``) and alerted by
    ``monitor_run`` (``OUT/with``): collisions, pilot ticks, take-overs and how consistent the
    pilot's reactions are (their spread), and the paired difference in pilot ticks per flight.

    Args:
        controller: the run folder of the VAE controller the monitor watches.
        monitor_run: an ``orchardnav monitor fit`` monitor (``OUT/monitor``).
        out: the output folder (``without/``, ``with/``, ``assist.json``).
        conditions, rows, flights_per_row, seed, workers, progress: as `evaluate`'s.
        rollout: camera, drone and pilot (`RolloutConfig`; its ``assist`` is set here).

    Returns:
        The report written to ``OUT/assist.json``.
    """
    import dataclasses

    from orchardnav.eval.evaluate import evaluate
    from orchardnav.eval.metrics import sample_summary
    from orchardnav.eval.rollout import RolloutConfig

    out = Path(out)
    base = rollout or RolloutConfig(record=False)
    docs = {}
    for arm, assist in (("without", None), ("with", str(Path(monitor_run).resolve()))):
        cfg = dataclasses.replace(base, assist=assist)
        docs[arm] = evaluate(controller, out / arm, conditions, rows, flights_per_row, True, seed,
                             cfg, workers, progress)
    arms = {arm: assist_arm(doc) for arm, doc in docs.items()}
    diff = [w - o for w, o in zip(arms["with"]["pilot_ticks_per_flight"],
                                  arms["without"]["pilot_ticks_per_flight"], strict=True)]
    report = {"controller": str(Path(controller).resolve()), "monitor": str(Path(monitor_run).resolve()),
              "arms": arms, "pilot_ticks_difference": sample_summary(diff)}
    tmp = out / ".assist.json.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out / "assist.json")
    return report
