"""``report.md``: the report document (`report.document`) as Markdown, ours beside the paper's."""

from __future__ import annotations

from typing import Any

from orchardnav.report.profile import NAMES

STRAIGHT_NAME = "fly straight (command 0), for reference"
"""The fly-straight reference's name in the tables."""


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def _p(v: float | None) -> str:
    """A p-value to four places, as the paper gives them; one below that as ``< 0.0001``."""
    return "-" if v is None else "< 0.0001" if v < 5e-5 else f"{v:.4f}"


def _ci(s: dict[str, Any], fmt) -> str:
    ci = s.get("ci95")
    return "-" if not ci else f"{fmt(ci[0])} – {fmt(ci[1])}"


def _cell(s: dict[str, Any], fmt, unit: str = "") -> str:
    """A `sample_summary` as ``mean (CI), n = N``, the mean followed by ``unit`` (`` m``)."""
    return f"{fmt(s['mean'])}{unit} ({_ci(s, fmt)}), n = {s['n']}"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def report_markdown(doc: dict[str, Any]) -> str:
    """The whole report as Markdown (figures linked beside it)."""
    paper = doc["paper"]
    out = [
        f"# Reproduction report: profile `{doc['profile']}`, seeds {doc['seeds']}",
        "",
        "Simulated reproduction of the paper's evaluation (Sec. 5.2). Per-flight values are pooled "
        "over the seeds; the spread across seeds is under *Seed spread*. Every interval is the 95 % "
        "confidence interval of the mean (Student's t).",
        "",
    ]
    out += ["## The paper's claims", ""]
    out += _table(
        ["claim", "reproduced here", "numbers"],
        [
            [c["claim"], {True: "yes", False: "no", None: "undecided"}[c["reproduced"]], c["evidence"]]
            for c in doc["claims"]
        ],
    )
    rate = doc["intervention_rate"]
    its = list(next(iter(rate.values())))
    out += [
        "",
        "## 1. Human intervention rate per iteration",
        "",
        "![intervention rate](intervention_rate.png)",
        "",
        f"Training flights of each iteration ({doc['power']['flights_per_iteration']} per controller and "
        f"seed). Paper: {paper['final_intervention_rate']}.",
        "",
    ]
    ref = doc.get("reference")
    rate_rows = [
        [NAMES.get(c, c)] + [_cell(s, _pct) for s in by.values()]
        for c, by in rate.items()
    ]
    if ref:
        rate_rows.append([STRAIGHT_NAME] + ["-"] * (len(its) - 1)
                         + [_cell(ref["intervention_rate"], _pct)])
    out += _table(["controller"] + [f"iteration {it}: mean (95 % CI)" for it in its], rate_rows)
    if ref:
        out += ["", f"{STRAIGHT_NAME}: a controller that never steers, on the last iteration's "
                "flights with the same pilot watching. Where it does nearly as well, the rows hardly "
                "ask for steering and the rates cannot separate the controllers."]
    if doc["ttests"]:
        out += [
            "",
            "t-tests of each baseline's per-flight rates against the VAE controller's (t > 0: the "
            "baseline needs the pilot more). The paper's (t, p) pairs reproduce to their printed digits "
            "with Student's equal-variance test at dof 18/19, 14 and 12, i.e. about 10, 8 and 7 flights "
            "per controller, so Student's is the test it used; Welch's (unequal variances) is beside it.",
            "",
        ]
        rows = []
        for b, by_it in doc["ttests"].items():
            for it, r in by_it.items():
                w = r.get("welch") or {}
                pp = r.get("paper") or {}
                rows.append(
                    [
                        f"VAE vs {NAMES.get(b, b)}",
                        it,
                        _ms(r["t"]),
                        _p(r["p"]),
                        _ms(w.get("t")),
                        _p(w.get("p")),
                        _ms(pp.get("t")),
                        _p(pp.get("p")),
                    ]
                )
        out += _table(
            ["comparison", "iteration", "Student t", "p", "Welch t", "p", "paper t", "paper p"], rows
        )
    pw = doc["power"]
    out += [
        "",
        f"With {pw['flights_per_iteration']} flights per controller and iteration, a two-sided "
        f"Student test at α = {pw['alpha']} detects a difference of d = {pw['detectable_effect_d']:.2f} "
        f"standard deviations with power {pw['power']} (per seed; pooling seeds detects smaller).",
    ]
    out += [
        "",
        "## 2–3. Distance flown before a failure, after the last iteration",
        "",
        "![distance](distance_before_failure.png) ![unseen orchards](unseen_orchards.png)",
        "",
        f"Agent-flown distance per failure (take-over or collision) per flight, m; a flight without a "
        f"failure counts its whole distance (a lower bound). Paper: {paper['distance_before_failure']} "
        "(its distances are in figures only).",
        "",
    ]
    dist = doc["distance_before_failure"]
    ctrls = doc["controllers"]
    ref_dist = ref["distance_before_failure"] if ref else None
    out += _table(
        ["place"] + [NAMES.get(c, c) for c in ctrls] + ([STRAIGHT_NAME] if ref_dist else []),
        [
            [part.replace("_", " ")]
            + [
                _cell(by[c], _m) if c in by else "not flown"
                for c in ctrls
            ]
            + ([_cell(ref_dist[part], _m) if part in ref_dist else "not flown"] if ref_dist else [])
            for part, by in dist.items()
        ],
    )
    out += [
        "",
        "## 4. Forward speed",
        "",
        "![speeds](speeds.png)",
        "",
        f"Unseen rows. Paper: {paper['speeds']}.",
        "",
    ]
    sp = doc["speeds"]
    speeds = list(next(iter(sp.values()))) if sp else []
    out += _table(
        ["controller"] + [f"{s} m/s" for s in speeds],
        [
            [NAMES.get(c, c)] + [_cell(by[s], _m) for s in speeds]
            for c, by in sp.items()
        ],
    )
    out += [
        "",
        "## 5. Processing time per frame",
        "",
        "From a 640×480 camera frame to the command, preprocessing included, batch 1, one thread, on "
        "this machine's CPU, on the runtime a drone flies: onnxruntime for the exported networks "
        "(`orchardnav export`), numpy for ross2013's features; torch beside it. The paper's on a "
        f"{paper['processing_time_hardware']}.",
        "",
    ]
    lat = doc["processing_time_ms"]
    out += _table(
        ["controller", "mean ± std (ms)", "median", "p99", "2 threads: median", "backend", "torch: median",
         "paper (ms)"],
        [
            [
                NAMES.get(c, c),
                f"{_ms(e['mean'])} ± {_ms(e['std'])}",
                _ms(e["median"]),
                _ms(e["p99"]),
                _ms(e["by_backend"][e["backend"]].get("threads_2", {}).get("median_ms")),
                e["backend"],
                _ms(e["by_backend"].get("torch", {}).get("threads_1", {}).get("median_ms")),
                (lambda pp: f"{pp['mean']:.2f} ± {pp['std']:.2f}" if pp else "-")(
                    paper["processing_time_ms"].get(c)
                ),
            ]
            for c, e in lat.items()
        ],
    )
    out += [
        "",
        "## 6. The pilot's commands against each controller's predictions",
        "",
        "![histograms](command_histograms.png)",
        "",
        "On each controller's training set (the pilot's ticks of its loop). Overlap: histogram intersection "
        "(1 = the same distribution).",
        "",
    ]
    out += _table(
        ["controller", "ticks", "intersection"],
        [
            [NAMES.get(c, c), str(h["ticks"]), _ms(h["intersection"])]
            for c, h in doc["command_histograms"].items()
        ],
    )
    out += [
        "",
        "## 7. Trajectories",
        "",
        "Agent blue, pilot red, the camera frame at each take-over "
        "(first seed; the flights with most take-overs first).",
        "",
    ]
    out += [f"![{f}]({f})" for f in doc.get("figures", []) if f.startswith("trajectories_")]
    out += [
        "",
        "## 8. Failure analysis",
        "",
        "![failures](failures.png)",
        "",
        "![failure examples](failure_examples.png)",
        "",
        "The VAE controller's camera at its take-overs (first seed), by place.",
        "",
        "Every failure of the evaluation flights: near a missing tree (within 3 m), near the row's end "
        "(within 4 m), a collision, and the pilot's rule that fired (a failure may count under several).",
        "",
    ]
    fail = doc["failures"]
    rules = sorted({r for f in fail.values() for r in f["by_rule"]})
    out += _table(
        ["controller", "failures", "per 100 m", "missing tree", "row end", "collisions"] + rules,
        [
            [
                NAMES.get(c, c),
                str(f["failures"]),
                _ms(f["failures_per_100m"]),
                str(f["near_missing_tree"]),
                str(f["near_row_end"]),
                str(f["collisions"]),
            ]
            + [str(f["by_rule"].get(r, 0)) for r in rules]
            for c, f in fail.items()
        ],
    )
    out += _beyond((doc.get("beyond") or {}).get("monitor"))
    out += _memory((doc.get("beyond") or {}).get("memory"))
    out += _mission((doc.get("beyond") or {}).get("mission"))
    out += ["", "## Seed spread", "", "Mean ± standard deviation over the seeds of each seed's mean.", ""]
    out += _table(
        ["controller", "final intervention rate", "distance before failure (m)"],
        [
            [
                NAMES.get(c, c),
                _spread(e.get("final_intervention_rate"), _pct),
                _spread(e.get("distance_before_failure_m"), _m),
            ]
            for c, e in doc["seed_spread"].items()
        ],
    )
    times = doc.get("wall_time_min") or {}
    if times:
        steps = list(next(iter(times.values())))
        out += ["", "## Run time", "", "Wall-clock minutes of each seed's steps on the machine that ran it.",
                ""]
        out += _table(["seed", *steps],
                      [[seed, *(f"{t.get(k, 0.0):.1f}" for k in steps)] for seed, t in times.items()])
    return "\n".join(out) + "\n"


MONITOR_SCORES = {"recon": "VAE reconstruction error", "latent": "latent distance to the training frames",
                  "ensemble": "policy ensemble's spread", "command": "command magnitude",
                  "turn": "yaw turned in the last second"}
"""The risk monitor's scores as the report names them."""


def _beyond(monitor: dict[str, Any] | None) -> list[str]:
    """The risk monitor's section (``beyond.monitor``), or nothing when it was not judged."""
    if not monitor:
        return []
    out = ["", "## Beyond the paper: a risk monitor that foretells take-overs", ""]
    if monitor["scores"] is None:
        return out + [f"Not judged: {'; '.join(monitor['errors'].values())}"]
    alarms = ", ".join(f"{a['score']} ≥ {a['threshold']:.3g}" for a in monitor["alarms"])
    out += [f"Each score on the held-out half of each seed's VAE-loop flights: a tick is risky "
            f"{monitor['horizon_s']:.1f} s or less before a take-over; the alarm's threshold gives at "
            f"most {monitor['false_alarm_budget_per_100m']:g} false alarms per 100 m on the other "
            f"half. Mean over the seeds (95 % CI), held-out take-overs per seed "
            f"{monitor['held_out_takeovers']}; the alarm each seed chose: {alarms}.", ""]
    rows = []
    for name, e in monitor["scores"].items():
        rows.append([MONITOR_SCORES.get(name, name), _cell(e["auc"], _p), _cell(e["foretold_fraction"], _pct),
                     _cell(e["lead_time_s_median"], _ms), _cell(e["false_alarms_per_100m"], _ms)])
    out += _table(["score", "AUC", "take-overs foretold", "median lead time (s)",
                   "false alarms per 100 m"], rows)
    if monitor["errors"]:
        out += ["", f"Seeds not judged: {monitor['errors']}"]
    return out


MEMORY_NAMES = {"vae": "VAE controller (no memory)", "vae-memory": "VAE controller with a memory"}
"""The gap flights' controllers as the report names them."""


def _memory(memory: dict[str, Any] | None) -> list[str]:
    """The memory policy's section (``beyond.memory``), or nothing when it was not flown."""
    if not memory:
        return []
    out = ["", "## Beyond the paper: a memory for missing trees", "",
           f"Both VAE loops' last policies on the same {memory['flights']} flights in rows {memory['rows']} "
           f"with {100 * memory['missing_rate']:.0f} % of the trees missing, each flown alone and under the "
           f"pilot's watch. A failure is at a gap when a missing tree is within 3 m of it along the row; "
           f"by chance its share would be the share of ticks at a gap. Mean (95 % CI).", ""]
    rows = []
    for name, a in memory["arms"].items():
        rows.append([MEMORY_NAMES.get(name, name), _cell(a["alone_distance_m"], _m),
                     f"{a['alone_collisions_at_gap']} of {a['alone_collisions']}",
                     _cell(a["failures_per_100m"], _ms), _cell(a["gap_failures_per_100m"], _ms),
                     _cell(a["gap_failure_share"], _pct), _cell(a["gap_tick_share"], _pct)])
    out += _table(["controller", "alone: m before a failure", "alone: collisions at a gap",
                   "watched: failures per 100 m", "at a gap per 100 m", "share at a gap", "ticks at a gap"],
                  rows)
    rows = [[what, _cell(d, fmt), _p(d["ttest"]["p"])] for what, d, fmt in (
        *((what, memory["paired"][k], fmt) for what, k, fmt in MEMORY_PAIRS),
        *((what, memory["seed_differences"][k], _ms) for what, k in MEMORY_SEED_DIFFERENCES))]
    out += ["", "The memory policy less the memoryless one, flight by flight on the same flights and seed by "
                "seed (paired t-test, two-sided):", ""]
    out += _table(["difference", "mean (95 % CI)", "p"], rows)
    return out


MEMORY_PAIRS = (("alone: m before a failure, per flight", "alone_distance_m", _m),
                ("watched: failures per flight", "watched_failures", _ms),
                ("watched: failures at a gap per flight", "watched_gap_failures", _ms))
"""``beyond.memory.paired``'s rows in the report: label, key, number format."""
MEMORY_SEED_DIFFERENCES = (("watched: failures per 100 m, per seed", "failures_per_100m"),
                           ("watched: failures at a gap per 100 m, per seed", "gap_failures_per_100m"))
"""``beyond.memory.seed_differences``' rows in the report: label, key."""


def _mission(mission: dict[str, Any] | None) -> list[str]:
    """The whole-block mission's section (``beyond.mission``), or nothing when it was not flown."""
    if not mission:
        return []
    rows = [f"{c} of {p} ({o})" for c, p, o in
            zip(mission["rows_completed"], mission["rows_planned"], mission["outcomes"], strict=True)]
    m = {k: _cell(mission[k], _m, unit) for k, unit in
         (("row_end_flag_m", " m"), ("time_min", " min"), ("end_before_m", " m"))}
    return ["", "## Beyond the paper: a whole block, row end to row end", "",
            f"A row-end detector (the VAE loop's encoder and a small head, fitted on half of the loop's "
            f"flights) reaches a held-out AUC of {_cell(mission['row_end_auc'], _p)}; its flag rises "
            f"{m['row_end_flag_m']} before the row's last tree on the held-out flights. "
            f"With it, the VAE loop's last policy flew the {mission['preset']} block at "
            f"{mission['speed']:g} m/s, the pilot watching in the lanes and a planned half-circle turn "
            f"between them. Rows completed per seed: {', '.join(rows)}; interventions per row "
            f"{_cell(mission['interventions_per_row'], _ms)}; {m['time_min']} a mission. The camera ended "
            f"{mission['ended_by_camera']} rows, the GPS geofence {mission['ended_by_geofence']}; control "
            f"passed {m['end_before_m']} before each row's last tree."]


def _spread(e: dict[str, Any] | None, fmt) -> str:
    if not e or e["mean"] is None:
        return "-"
    values = ", ".join(fmt(v) for v in e["values"])
    return f"{fmt(e['mean'])} ± {fmt(e['std'])} ({values})"


def headline(doc: dict[str, Any]) -> str:
    """A few lines for the terminal: the final intervention rates and the paper's claims."""
    rate = doc["intervention_rate"]
    lines = [f"profile {doc['profile']}, seeds {doc['seeds']}"]
    for c, by in rate.items():
        its = ", ".join(f"{it}: {_pct(s['mean'])}" for it, s in by.items())
        lines.append(f"  intervention rate, {NAMES.get(c, c)}: {its}")
    for claim in doc["claims"]:
        verdict = {True: "reproduced", False: "NOT reproduced", None: "undecided"}[claim["reproduced"]]
        lines.append(f"  {verdict}: {claim['claim']}")
    return "\n".join(lines)
