"""Figures drawn from saved results (metrics JSON, flight ``.json``/``.npz``), never live objects."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.offsetbox import AnnotationBbox, OffsetImage  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from orchardnav.eval.failures import flight_orchard  # noqa: E402
from orchardnav.eval.rollout import FlightResult  # noqa: E402
from orchardnav.pilot.intervention import RULES  # noqa: E402
from orchardnav.world.generate import make_orchard  # noqa: E402
from orchardnav.world.spec import SEASONS, TIMES_OF_DAY  # noqa: E402
from orchardnav.world.topdown import AGENT_COLOR, PILOT_COLOR, Track, draw_map, save_map  # noqa: E402


def flight_map(result: FlightResult, path: str | Path) -> Path:
    """Top-down map of one flight: the orchard it flew, the pilot's segments red, the agent's blue."""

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
        ax.bar(centres, np.asarray(h["agent"]) / total, width, color=AGENT_COLOR, label="agent")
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
    bold; a reference controller on the same evaluation flights as a dashed line at its mean."""
    cols, seeds = table["columns"], table["per_seed"]
    panels = [("rate", "training flights: intervention rate (%)", 100.0)]
    if any(v is not None for s in seeds.values() for v in s["eval_rate"].values()):
        panels += [("eval_rate", "evaluation, watched: intervention rate (%)", 100.0),
                   ("alone_m", "evaluation, alone: distance (m)", 1.0)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (what, title, scale) in zip(axes[0], panels, strict=True):
        keys = [k for k in cols[what] if what != "eval_rate" or k.startswith("policy_")]
        x = np.arange(len(keys))
        for seed, s in seeds.items():
            y = [np.nan if s[what].get(k) is None else scale * s[what][k] for k in keys]
            ax.plot(x, y, marker="o", alpha=0.5, label=f"seed {seed}")
        means = [table["spread"][what][k]["mean"] for k in keys]
        mean = [np.nan if m is None else scale * m for m in means]
        ax.plot(x, mean, color="k", linewidth=2.5, label="mean")
        for ref in [k for k in cols[what] if k not in keys]:
            m = table["spread"][what][ref]["mean"]
            if m is not None:
                ax.axhline(scale * m, color="0.4", linestyle="--", linewidth=1.2)
                ax.annotate(ref, (x[-1], scale * m), fontsize=7, color="0.3", ha="right", va="bottom")
        ax.set_xticks(x, [k.replace("_", " ") for k in keys])
        ax.set_title(title, fontsize=9)
        ax.set_ylim(bottom=0)
    axes[0][0].legend(fontsize=7)
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


INSET_HEIGHT_PT = 38.0
"""Height of a take-over's camera inset on the trajectory figure, points."""


def _frame_insets(ax: plt.Axes, result: FlightResult) -> None:
    """Mark each take-over on ``ax`` and put its camera frame next to it, a thin line between.

    Insets alternate above and below the lane and step sideways, so close take-overs stay apart;
    in the row's last fifth they lean left, off the legend.
    """
    frames = result.takeover_frames
    x_hi = float(ax.get_xlim()[1])
    for j, t in enumerate(result.takeovers):
        x, y = (float(v) for v in result.xy_world[int(t["tick"])])
        ax.plot(x, y, marker="o", ms=5, mfc="none", mec=PILOT_COLOR, mew=1.2, zorder=6)
        if j >= len(frames):
            continue
        frame = frames[j]  # (H, W, 3) uint8
        side = 1.0 if j % 2 == 0 else -1.0
        dx = 12.0 * (j % 3 - 1) - (45.0 if x > 0.8 * x_hi else 0.0)
        box = OffsetImage(frame, zoom=INSET_HEIGHT_PT / max(1, frame.shape[0]))
        ab = AnnotationBbox(
            box, (x, y), xybox=(dx, side * 40.0), xycoords="data", boxcoords="offset points",
            pad=0.15, bboxprops={"lw": 0.6, "ec": PILOT_COLOR},
            arrowprops={"arrowstyle": "-", "lw": 0.6, "color": PILOT_COLOR}, annotation_clip=False, zorder=7,
        )
        ax.add_artist(ab)


def trajectory_figure(
    results: Sequence[FlightResult], path: str | Path, title: str = "", max_flights: int = 4
) -> Path:
    """Top-down maps of flights, one panel per flight stacked, with the camera frame at each take-over.

    Each panel is the orchard's lane the flight flew (``world.topdown.draw_map``), the agent's
    segments blue and the pilot's red, a circle at each take-over and, for the first
    ``len(result.takeover_frames)`` of them, the camera frame the agent saw there.

    Args:
        results: flights (saved results); the first ``max_flights`` are drawn.
        path: PNG to write.
        title: figure title; none when empty.
        max_flights: most panels drawn, ≥ 1.

    Raises:
        ValueError: no flights, or ``max_flights`` < 1.
    """
    if max_flights < 1 or not results:
        raise ValueError(f"need ≥ 1 flight and max_flights ≥ 1, got {len(results)} and {max_flights}")
    shown = list(results)[:max_flights]
    fig, axes = plt.subplots(len(shown), 1, figsize=(14.0, 2.9 * len(shown)), squeeze=False)
    for ax, r in zip(axes[:, 0], shown, strict=True):
        m = r.metrics
        end = "x" if m["outcome"] == "collision" else ""
        draw_map(flight_orchard(r.spec.conditions), [Track(r.xy_world, r.pilot, "", end)],
                 lanes=[r.spec.conditions.row], ax=ax)
        _frame_insets(ax, r)
        n = len(r.takeovers)
        takeovers = f"{n} take-over{'' if n == 1 else 's'}"
        ax.set_title(f"{r.spec.key}: {m['outcome']}, {m['distance_m']:.1f} m, {takeovers}", fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _per_100m(count: float, distance: float) -> float:
    """``count`` per 100 m of ``distance``; 0 when nothing was flown."""
    return 100.0 * count / distance if distance > 0 else 0.0


def _grouped_bars(ax: plt.Axes, groups: Sequence[str], values: Mapping[str, Sequence[float]]) -> None:
    """One bar per controller (``values``: name → one value per group) in each group."""
    x = np.arange(len(groups))
    width = 0.8 / max(1, len(values))
    for i, (name, v) in enumerate(values.items()):
        ax.bar(x - 0.4 + width * (i + 0.5), v, width, label=name)
    ax.set_xticks(x, groups, fontsize=8)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)


def failure_figure(summaries: Mapping[str, dict], path: str | Path) -> Path:
    """Failures per 100 m flown by cause, and by season and time of day, one bar per controller.

    Top: near a missing tree, near the row's end, collisions and each take-over rule (a failure
    can count under several). Bottom: failures per 100 m flown in each season × time of day in
    which any controller flew. Controllers without failures draw zero bars.

    Args:
        summaries: controller name → its ``eval.failures.failure_summary``.
        path: PNG to write.

    Raises:
        ValueError: no summaries.
    """
    if not summaries:
        raise ValueError("failure_figure needs at least one controller's summary")
    rules = [*RULES, *sorted({k for s in summaries.values() for k in s["by_rule"]} - set(RULES))]
    causes = ["near missing tree", "near row end", "collision", *(r.replace("_", " ") for r in rules)]
    by_cause = {
        name: [_per_100m(c, s["distance_m"])
               for c in (s["near_missing_tree"], s["near_row_end"], s["collisions"],
                         *(s["by_rule"].get(r, 0) for r in rules))]
        for name, s in summaries.items()
    }
    cells = [(se, t) for se in SEASONS for t in TIMES_OF_DAY
             if any(s["distance_by_season_time_of_day"][se][t] > 0 for s in summaries.values())]
    by_cell = {
        name: [_per_100m(s["by_season_time_of_day"][se][t], s["distance_by_season_time_of_day"][se][t])
               for se, t in cells]
        for name, s in summaries.items()
    }
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(max(7.0, 0.9 * max(len(causes), len(cells)) + 2.0), 6.4))
    _grouped_bars(top, causes, by_cause)
    top.set_ylabel("failures per 100 m flown")
    top.set_title("failures by cause", fontsize=10)
    if cells:
        _grouped_bars(bottom, [f"{se}\n{t}" for se, t in cells], by_cell)
    else:
        bottom.text(0.5, 0.5, "no distance flown", ha="center", va="center", transform=bottom.transAxes)
    bottom.set_ylabel("failures per 100 m flown")
    bottom.set_title("failures by season and time of day", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


FAILURE_PLACES = ("near a missing tree", "near the row end", "elsewhere")
"""The rows of `failure_examples`, the places of the paper's failure-case figure and the rest."""


def failure_examples(results: Sequence[FlightResult], path: str | Path, per_place: int = 4) -> Path:
    """The camera frame at take-overs, a row per place (the paper's failure-case figure): near a
    missing tree, near the row's end, and elsewhere; each captioned with its flight, the
    distance along the row and the pilot's rule that fired. Only take-overs whose frame was kept
    (`FlightResult.takeover_frames`) can be shown; a row without one says so.

    Args:
        results: flights (saved results).
        path: PNG to write.
        per_place: most frames per row, ≥ 1.
    """
    from orchardnav.eval.failures import failure_causes

    if per_place < 1:
        raise ValueError(f"per_place must be ≥ 1, got {per_place}")
    shown: dict[str, list[tuple[np.ndarray, str]]] = {p: [] for p in FAILURE_PLACES}
    for r in results:
        for j, cause in enumerate(failure_causes(r)):
            if j >= len(r.takeover_frames):
                break
            place = FAILURE_PLACES[0] if cause["near_missing_tree"] else (
                FAILURE_PLACES[1] if cause["near_row_end"] else FAILURE_PLACES[2])
            if len(shown[place]) < per_place:
                rules = ", ".join(x.replace("_", " ") for x in cause["rules"])
                shown[place].append((r.takeover_frames[j], f"{r.spec.key}, {cause['x_m']:.1f} m\n{rules}"))
    size = (2.2 * per_place, 2.5 * len(FAILURE_PLACES))
    fig, axes = plt.subplots(len(FAILURE_PLACES), per_place, figsize=size, squeeze=False)
    for row, place in zip(axes, FAILURE_PLACES, strict=True):
        for k, ax in enumerate(row):
            ax.set_xticks([])
            ax.set_yticks([])
            if k < len(shown[place]):
                frame, caption = shown[place][k]
                ax.imshow(frame)
                ax.set_xlabel(caption, fontsize=7)
            else:
                ax.axis("off")
                if k == 0:
                    ax.text(0.5, 0.5, "no take-over here", ha="center", va="center", fontsize=8,
                            transform=ax.transAxes)
        row[0].set_title(place, fontsize=9, loc="left")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def monitor_figure(report: Mapping[str, Any], path: str | Path) -> Path:
    """A risk monitor's report (`orchardnav.eval.monitor`) on its held-out flights: each
    score's ROC with its AUC, and the alarm's lead times before the take-overs it foretold."""
    fig, (roc_ax, lead_ax) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    alarm = report["alarm"]["score"]
    for name, doc in report["scores"].items():
        held = doc["held_out"]
        if held["roc"]["fpr"]:
            auc = "–" if held["auc"] is None else f"{held['auc']:.2f}"
            roc_ax.plot(held["roc"]["fpr"], held["roc"]["tpr"], lw=2.0 if name == alarm else 1.0,
                        label=f"{name}: AUC {auc}, {held['false_alarms_per_100m'] or 0:.1f} FA/100 m")
    roc_ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls="--")
    roc_ax.set_xlabel("false-positive rate (ticks)")
    roc_ax.set_ylabel(f"true-positive rate (ticks ≤ {report['horizon_s']:.1f} s before a take-over)")
    roc_ax.legend(fontsize=7, loc="lower right")
    held = report["scores"][alarm]["held_out"]
    leads = held["lead_times_s"]
    if leads:
        lead_ax.hist(leads, bins=np.linspace(0.0, report["horizon_s"], 11), color="C0")
    share = held["foretold_fraction"]
    lead_ax.set_title(f"alarm '{alarm}': {held['foretold']} of {held['takeovers']} take-overs "
                      f"foretold" + (f" ({100 * share:.0f} %)" if share is not None else ""), fontsize=9)
    lead_ax.set_xlabel("lead time before the take-over (s)")
    lead_ax.set_ylabel("take-overs")
    lead_ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
