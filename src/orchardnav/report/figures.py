"""The paper's result figures (Sec. 4.2 and 5), drawn from plain numbers (saved JSON), never live objects.

Every figure shows per-flight values with the mean and Student's 95 % confidence interval of
the mean (`orchardnav.eval.metrics.sample_summary`), as the paper's box plots do. A group with
one flight has its mean and no interval; a group with no flight is left out of its panel.
Each function saves a PNG (110 dpi, tight), closes the figure and returns the file's path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from orchardnav.eval.metrics import COMMAND_BINS, histogram_intersection, sample_summary  # noqa: E402

DPI = 110
"""Resolution of the saved figures, dots per inch."""


def _colours(names: Sequence[str]) -> dict[str, Any]:
    """One colour per controller, in order (matplotlib's tab10 cycle)."""
    cycle = plt.get_cmap("tab10")
    return {name: cycle(i % 10) for i, name in enumerate(names)}


def _union(groups: Sequence[Mapping[Any, Any]]) -> list[Any]:
    """The keys of several mappings, each once, in first-seen order."""
    seen: dict[Any, None] = {}
    for g in groups:
        seen.update(dict.fromkeys(g))
    return list(seen)


def _ci_error(summary: Mapping[str, Any]) -> tuple[list[float], list[float]]:
    """Matplotlib's asymmetric ``yerr`` from a ``sample_summary``: ([below], [above])."""
    lo, hi = summary["ci95"]
    return [summary["mean"] - lo], [hi - summary["mean"]]


def _offsets(n: int, width: float) -> np.ndarray:
    """(n,) centres of n side-by-side items filling ``width`` around 0."""
    return (np.arange(n) - (n - 1) / 2.0) * (width / max(n, 1))


def _grouped_axes(groups: int, names: Sequence[str], group_width: float):
    """A figure for ``groups`` groups of one item per name: (fig, ax, colours, item width,
    (len(names),) item offsets within a group)."""
    fig, ax = plt.subplots(figsize=(group_width * max(groups, 1) * max(len(names), 1) + 2.5, 3.6))
    return fig, ax, _colours(names), 0.8 / max(len(names), 1), _offsets(len(names), 0.8)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def rate_boxplot(
    rates: Mapping[str, Mapping[str, Sequence[float]]],
    path: str | Path,
    paper_means: Mapping[str, Sequence[float | None]] | None = None,
) -> Path:
    """Human intervention rate against training iteration for every controller (the paper's
    box-plot figure): grouped boxes per iteration, one colour per controller, the mean (white
    diamond) with its 95 % confidence interval (black bar) drawn over each box.

    Args:
        rates: controller → iteration label (``"1"``, ``"2"``, …) → per-flight intervention
            rates, fractions in [0, 1] (plotted in %).
        path: the PNG to write.
        paper_means: controller → the paper's mean rate per iteration (fractions, in the order
            of the iteration labels; None where it gives none), drawn as hollow markers.
    """
    names = list(rates)
    iterations = _union(list(rates.values()))
    fig, ax, colours, width, offsets = _grouped_axes(len(iterations), names, 1.1)
    for j, name in enumerate(names):
        for k, it in enumerate(iterations):
            s = sample_summary([100.0 * v for v in rates[name].get(it, ())])
            if not s["n"]:
                continue
            x = k + offsets[j]
            ax.boxplot([s["values"]], positions=[x], widths=0.85 * width, patch_artist=True,
                       showfliers=False, manage_ticks=False,
                       boxprops={"facecolor": colours[name], "alpha": 0.45},
                       medianprops={"color": colours[name]},
                       whiskerprops={"color": colours[name]}, capprops={"color": colours[name]})
            ax.scatter(np.full(s["n"], x), s["values"], s=9, color=colours[name], zorder=3)
            ax.errorbar([x], [s["mean"]], yerr=_ci_error(s), fmt="D", ms=5, color="k",
                        mfc="white", capsize=3, zorder=4)
        for k, mean in enumerate((paper_means or {}).get(name, ())[: len(iterations)]):
            if mean is not None:
                ax.scatter([k + offsets[j]], [100.0 * mean], s=55, facecolors="none",
                           edgecolors=colours[name], linewidths=1.5, zorder=5)
    ax.set_xticks(range(len(iterations)), [str(it) for it in iterations])
    ax.set_xlim(-0.6, max(len(iterations), 1) - 0.4)
    ax.set_xlabel("training iteration")
    ax.set_ylabel("human intervention rate per flight (%)")
    ax.set_ylim(bottom=0)
    handles: list[Any] = [Patch(facecolor=colours[n], alpha=0.6, label=n) for n in names]
    handles.append(Line2D([], [], color="k", marker="D", mfc="white", label="mean, 95 % CI"))
    if paper_means:
        handles.append(Line2D([], [], color="grey", marker="o", mfc="none", ls="", ms=8,
                              label="paper"))
    ax.legend(handles=handles, fontsize=8)
    return _save(fig, path)


def distance_bars(
    sections: Mapping[str, Mapping[str, Sequence[float]]],
    path: str | Path,
    ylabel: str = "distance before failure (m)",
) -> Path:
    """Mean distance before a failure per controller in each environment (the paper's bar
    figures for the mixed orchard's training and unseen rows, and for walnut and almond): grouped
    bars of the mean with 95 % confidence-interval error bars, the flights as dots.

    Args:
        sections: section (``"training rows"``, ``"unseen rows"``, …) → controller → per-flight
            values (m for distances).
        path: the PNG to write.
        ylabel: the value axis' label, with its unit.
    """
    names = _union(list(sections.values()))
    labels = list(sections)
    fig, ax, colours, width, offsets = _grouped_axes(len(labels), names, 1.0)
    for k, section in enumerate(labels):
        for j, name in enumerate(names):
            s = sample_summary(sections[section].get(name, ()))
            if not s["n"]:
                continue
            x = k + offsets[j]
            ax.bar([x], [s["mean"]], width * 0.9, yerr=_ci_error(s), capsize=3,
                   color=colours[name], alpha=0.7, label=name)
            spread = _offsets(s["n"], 0.5 * width) if s["n"] > 1 else np.zeros(1)
            ax.scatter(x + spread, s["values"], s=10, color="k", alpha=0.6, zorder=3)
    ax.set_xticks(range(len(labels)), labels)
    ax.set_xlim(-0.6, max(len(labels), 1) - 0.4)
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0)
    _dedup_legend(ax)
    return _save(fig, path)


def _dedup_legend(ax: plt.Axes) -> None:
    """A legend with each label once (a controller has a bar in several sections)."""
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    if unique:
        ax.legend(unique.values(), unique.keys(), fontsize=8)


def speed_plot(speeds: Mapping[str, Mapping[float, Sequence[float]]], path: str | Path) -> Path:
    """Distance before a failure against forward speed (the paper's speed figure): per
    controller, the mean with its 95 % confidence interval at each speed, joined by a line,
    the flights as dots.

    Args:
        speeds: controller → forward speed (m/s) → per-flight distances (m).
        path: the PNG to write.
    """
    names = list(speeds)
    colours = _colours(names)
    all_speeds = sorted({float(v) for d in speeds.values() for v in d})
    gap = min(np.diff(all_speeds)) if len(all_speeds) > 1 else 1.0
    dodge = _offsets(len(names), 0.15 * gap)  # side by side, so the error bars don't overlap
    fig, ax = plt.subplots(figsize=(4.8, 3.6))
    for j, name in enumerate(names):
        xs, means = [], []
        for speed in sorted(speeds[name], key=float):
            s = sample_summary(speeds[name][speed])
            if not s["n"]:
                continue
            x = float(speed) + dodge[j]
            ax.errorbar([x], [s["mean"]], yerr=_ci_error(s), fmt="o", color=colours[name], capsize=3)
            ax.scatter(np.full(s["n"], x), s["values"], s=8, color=colours[name], alpha=0.4)
            xs.append(x)
            means.append(s["mean"])
        ax.plot(xs, means, color=colours[name], label=name)
    ax.set_xticks(all_speeds, [f"{v:g}" for v in all_speeds])
    ax.set_xlabel("forward speed (m/s)")
    ax.set_ylabel("distance before failure (m)")
    ax.set_ylim(bottom=0)
    if names:
        ax.legend(fontsize=8)
    return _save(fig, path)


def prediction_histogram(
    labels: np.ndarray, predictions: np.ndarray, bins: np.ndarray | None = None
) -> dict[str, Any]:
    """One controller's entry of `prediction_histograms` from its arrays (JSON-ready).

    Values outside the bins are counted in the edge bins (commands are clipped to [-1, 1]).

    Args:
        labels: (N,) the pilot's normalised commands.
        predictions: (M,) the controller's commands on the same ticks (usually M = N).
        bins: (K + 1,) bin edges; default `orchardnav.eval.metrics.COMMAND_BINS`.

    Returns:
        ``{"bins": edges, "pilot": counts, "prediction": counts, "intersection": float}``; the
        intersection (`histogram_intersection`) is None when either array is empty.
    """
    edges = np.asarray(COMMAND_BINS if bins is None else bins, dtype=np.float64)
    if edges.ndim != 1 or len(edges) < 2 or (np.diff(edges) <= 0).any():
        raise ValueError(f"bins must be ≥ 2 increasing edges, got {edges.tolist()}")

    def counts(values: np.ndarray) -> np.ndarray:
        v = np.clip(np.asarray(values, dtype=np.float64).reshape(-1), edges[0], edges[-1])
        return np.histogram(v, edges)[0]

    pilot, pred = counts(labels), counts(predictions)
    both = pilot.sum() > 0 and pred.sum() > 0
    return {
        "bins": edges.tolist(),
        "pilot": pilot.tolist(),
        "prediction": pred.tolist(),
        "intersection": histogram_intersection(pilot, pred) if both else None,
    }


def prediction_histograms(hists: Mapping[str, Mapping[str, Any]], path: str | Path) -> Path:
    """The pilot's commands against each controller's predictions on the training data (the
    paper's histogram figure, Sec. 5): one panel per controller, both as probability densities,
    the histogram intersection in the panel's title.

    Args:
        hists: controller → `prediction_histogram`'s entry (``bins``, ``pilot``,
            ``prediction``, ``intersection``).
        path: the PNG to write.
    """
    names = list(hists)
    fig, axes = plt.subplots(1, max(len(names), 1), figsize=(3.3 * max(len(names), 1), 3.0),
                             sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names, strict=False):
        h = hists[name]
        edges = np.asarray(h["bins"], dtype=np.float64)
        for key, style in (("pilot", {"color": "tab:red", "alpha": 0.35, "histtype": "stepfilled"}),
                           ("prediction", {"color": "tab:blue", "histtype": "step", "linewidth": 1.8})):
            c = np.asarray(h[key], dtype=np.float64)
            if c.sum() > 0:
                ax.hist(edges[:-1], edges, weights=c, density=True, label=key, **style)
        x = h.get("intersection")
        ax.set_title(f"{name}: intersection {x:.2f}" if x is not None else f"{name}: no data",
                     fontsize=9)
        ax.set_xlabel("normalised command")
    axes[0][0].set_ylabel("probability density")
    if names:
        axes[0][0].legend(fontsize=8)
    return _save(fig, path)
