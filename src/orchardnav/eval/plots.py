"""Figures drawn from saved results (metrics JSON, flight ``.json``/``.npz``), never live objects."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orchardnav.eval.rollout import FlightResult  # noqa: E402
from orchardnav.world.generate import make_orchard
from orchardnav.world.topdown import Track, save_map


def flight_map(result: FlightResult, path: str | Path) -> Path:
    """Top-down map of one flight: the orchard it flew, the pilot's segments red, the agent's cyan."""

    s = result.spec
    spec = make_orchard(s.conditions.orchard_options())
    m = result.metrics
    rate = m.get("intervention_rate")
    label = f"{s.key}: {m['outcome']}, {m['distance_m']:.1f} m" + (
        f", {m['interventions']} take-overs, {100 * rate:.1f} % pilot" if rate is not None else "")
    end = "x" if m["outcome"] == "collision" else ""
    return save_map(spec, path, [Track(result.xy_world, result.pilot, label, end)], lanes=[s.conditions.row])


def _load(paths: Sequence[str | Path]) -> list[dict]:
    return [json.loads(Path(p).read_text()) for p in paths]


def intervention_boxplot(metrics_paths: Sequence[str | Path], path: str | Path) -> Path | None:
    """Box plot of the per-flight intervention rates of each iteration (the paper's Fig. 6 style).

    Returns None (and draws nothing) when no iteration has agent flights.
    """
    docs = [d for d in _load(metrics_paths) if "rollouts" in d]
    if not docs:
        return None
    rates = [100.0 * np.asarray(d["rollouts"]["intervention_rates"]) for d in docs]
    names = [f"{d['iteration']}\n{100 * d['rollouts']['intervention_rate']:.1f} %" for d in docs]
    fig, ax = plt.subplots(figsize=(1.2 * len(docs) + 2.5, 3.5))
    ax.boxplot(rates, showmeans=True)
    ax.set_xticks(range(1, len(names) + 1), names)
    for i, r in enumerate(rates, start=1):
        ax.scatter(np.full(len(r), i), r, s=10, color="k", alpha=0.5, zorder=3)
    ax.set_xlabel("iteration (pooled rate under each)")
    ax.set_ylabel("intervention rate per flight (%)")
    ax.set_ylim(bottom=0)
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def command_histograms(metrics_paths: Sequence[str | Path], path: str | Path) -> Path:
    """The commands flown per iteration, agent and pilot ticks stacked (density per iteration)."""
    docs = _load(metrics_paths)
    fig, axes = plt.subplots(1, len(docs), figsize=(3.0 * len(docs), 2.8), sharey=True, squeeze=False)
    for ax, d in zip(axes[0], docs, strict=True):
        h = d["commands"]
        bins = np.asarray(h["bins"])
        centres, width = 0.5 * (bins[1:] + bins[:-1]), np.diff(bins)
        total = max(1, sum(h["agent"]) + sum(h["pilot"]))
        ax.bar(centres, np.asarray(h["agent"]) / total, width, color="tab:cyan", label="agent")
        ax.bar(centres, np.asarray(h["pilot"]) / total, width, bottom=np.asarray(h["agent"]) / total,
               color="tab:red", label="pilot")
        ax.set_title(f"iteration {d['iteration']}")
        ax.set_xlabel("command")
    axes[0][0].set_ylabel("share of ticks")
    axes[0][0].legend(fontsize=8)
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def seed_plot(table: dict, path: str | Path) -> Path:
    """A seed sweep (`imitation.seeds.seed_table`): the intervention rate per iteration, and with
    evaluation flights each policy's watched rate and distance alone; a line per seed, the mean
    bold."""
    cols, seeds = table["columns"], table["per_seed"]
    panels = [("rate", "training flights: intervention rate (%)", 100.0)]
    if any(v is not None for s in seeds.values() for v in s["eval_rate"].values()):
        panels += [("eval_rate", "evaluation, watched: intervention rate (%)", 100.0),
                   ("alone_m", "evaluation, alone: distance (m)", 1.0)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (what, title, scale) in zip(axes[0], panels, strict=True):
        keys = cols[what]
        x = np.arange(len(keys))
        for seed, s in seeds.items():
            y = [np.nan if s[what].get(k) is None else scale * s[what][k] for k in keys]
            ax.plot(x, y, marker="o", alpha=0.5, label=f"seed {seed}")
        means = [table["spread"][what][k]["mean"] for k in keys]
        mean = [np.nan if m is None else scale * m for m in means]
        ax.plot(x, mean, color="k", linewidth=2.5, label="mean")
        ax.set_xticks(x, [k.replace("_", " ") for k in keys])
        ax.set_title(title, fontsize=9)
        ax.set_ylim(bottom=0)
    axes[0][0].legend(fontsize=7)
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
