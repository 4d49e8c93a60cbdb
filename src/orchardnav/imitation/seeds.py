"""The imitation loop over several seeds: one run per seed, and the table of their results.

A single run of the loop is one draw: the closed loop diverges from machine to machine and
from seed to seed, so a claim about the loop is a claim about its spread over seeds.
``run_seeds(W, profile, seeds)`` runs (or continues) `run_dagger` in ``W/seed_S`` for each seed
and writes ``W/seeds.json`` (`seed_table`) and ``W/seeds.png``; each seed's workdir is an
ordinary one (resumable, refusing another profile).

Per seed and iteration the table holds the intervention rate of the agent's training flights
under the pilot's watch (iterations 1…N, and the final policy), and with ``eval_flights`` the
evaluation of each fitted policy 0…N: its watched rate (all evaluation flights, and the
training rows and unseen rows apart), its distance flown alone, and the reference controllers'
watched rate on the same flights. Below it: mean and standard deviation over seeds, Welch's
t-test of the last iteration's per-flight rates against the first's, per seed and pooled over
seeds, and paired t-tests over the evaluation flights of every seed: the last policy against
policy 0 and against each reference.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Workers
from orchardnav.eval.metrics import paired_ttest, welch_ttest
from orchardnav.imitation.loop import run_dagger, write_json
from orchardnav.imitation.profile import DaggerProfile
from orchardnav.paths import make_folder

SEEDS_FILE = "seeds.json"
"""The sweep's table (written after every seed's run has finished)."""


SPLIT = ("eval_training_rows", "eval_unseen_rows")
"""The table's evaluation rates over the training rows and over the unseen rows apart."""


def seed_dir(workdir: Path, seed: int) -> Path:
    """``W/seed_S``: the workdir of seed ``seed``'s run."""
    return Path(workdir) / f"seed_{seed}"


def run_seeds(
    workdir: str | Path,
    profile: DaggerProfile,
    seeds: list[int],
    workers: Workers = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or continue) the loop of ``profile`` once per seed in ``W/seed_S``; returns the table.

    The profile's own seed is replaced by each of ``seeds`` in turn.
    """
    if not seeds or len(set(seeds)) != len(seeds):
        raise OrchardNavError(f"seeds: name one or more distinct seeds, got {seeds}")
    workdir = Path(workdir)
    make_folder(workdir, "sweep folder", "--workdir")
    for seed in seeds:
        run_dagger(seed_dir(workdir, seed), dataclasses.replace(profile, seed=seed), workers, progress)
    table = seed_table(workdir, seeds)
    write_json(workdir / SEEDS_FILE, table)
    from orchardnav.eval.plots import seed_plot

    seed_plot(table, workdir / "seeds.png")
    return table


def _spread(values: list[float | None]) -> dict[str, float | None]:
    vals = [v for v in values if v is not None]
    if not vals:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(np.mean(vals)), "std": float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0,
            "n": len(vals)}


def _ttest(first: list[float], last: list[float]) -> dict[str, float] | None:
    if len(first) < 2 or len(last) < 2:
        return None
    res = welch_ttest(first, last)
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in res.items()}


def _paired(per_seed: dict[str, dict[str, Any]], a: str, b: str) -> dict[str, Any] | None:
    """Paired t-test of evaluation rates, ``a`` less ``b`` flight by flight, pooled over seeds
    (None where a seed lacks either's per-flight rates)."""
    diffs = []
    for s in per_seed.values():
        x, y = s["eval_rates"].get(a), s["eval_rates"].get(b)
        if not x or not y or len(x) != len(y):
            return None
        diffs += [u - v for u, v in zip(x, y, strict=True)]
    res = paired_ttest(diffs)
    if res["t"] is None:
        return None
    return {**res, "mean_difference": float(np.mean(diffs)), "n": len(diffs)}


EVALUATION_ENTRIES = {
    "eval_rate": "eval_intervention_rate",
    "eval_rates": "eval_intervention_rates",
    "eval_training_rows": "eval_rate_training_rows",
    "eval_unseen_rows": "eval_rate_unseen_rows",
}
"""A seed's table entries of a policy's or a reference's evaluation, and the summary's names."""


def _add_evaluation(entry: dict[str, Any], key: str, summary_row: dict[str, Any]) -> None:
    """Put the evaluation of a policy or a reference (a row of `summary.json`) under ``key``."""
    for what, name in EVALUATION_ENTRIES.items():
        entry[what][key] = summary_row.get(name)


def seed_table(workdir: str | Path, seeds: list[int]) -> dict[str, Any]:
    """The results of the seeds' finished runs in ``workdir`` (see the module's docstring).

    ``columns`` names the entries: ``iter_K`` / ``final`` the training flights' pooled
    intervention rate; ``policy_K`` the evaluation of the policy fitted at K (``eval_rate``,
    ``alone_m``).
    """
    workdir = Path(workdir)
    per_seed: dict[str, dict[str, Any]] = {}
    for seed in seeds:
        path = seed_dir(workdir, seed) / "summary.json"
        if not path.is_file():
            raise OrchardNavError(f"{path}: missing; the run of seed {seed} has not finished")
        summary = json.loads(path.read_text())
        rows = {str(r["iteration"]): r for r in summary["iterations"]}
        its = sorted(int(k) for k in rows if k.isdigit())
        entry: dict[str, Any] = {"rate": {}, "eval_rate": {}, "eval_training_rows": {},
                                 "eval_unseen_rows": {}, "alone_m": {}, "rates": {}, "eval_rates": {}}
        for k in its:
            r = rows[str(k)]
            if k > 0:
                entry["rate"][f"iter_{k}"] = r["intervention_rate"]
                entry["rates"][f"iter_{k}"] = r["intervention_rates"]
            _add_evaluation(entry, f"policy_{k}", r)
            entry["alone_m"][f"policy_{k}"] = r.get("alone_distance_m")
        for name, ref in summary.get("references", {}).items():
            _add_evaluation(entry, name, ref)
        if "final" in rows:
            entry["rate"]["final"] = rows["final"]["intervention_rate"]
            entry["rates"]["final"] = rows["final"]["intervention_rates"]
        first, last = f"iter_{its[1]}" if len(its) > 1 else None, f"iter_{its[-1]}"
        if first is not None:
            entry["ttest_last_vs_first"] = _ttest(entry["rates"][first], entry["rates"][last])
            if "final" in entry["rates"]:
                entry["ttest_final_vs_first"] = _ttest(entry["rates"][first], entry["rates"]["final"])
        per_seed[str(seed)] = entry
    what_keys = ("rate", "eval_rate", "eval_training_rows", "eval_unseen_rows", "alone_m")
    keys = {what: list(next(iter(per_seed.values()))[what]) for what in what_keys}
    spread = {what: {k: _spread([per_seed[s][what].get(k) for s in per_seed]) for k in ks}
              for what, ks in keys.items()}
    pooled: dict[str, Any] = {}
    rate_keys = keys["rate"]
    iter_keys = [k for k in rate_keys if k.startswith("iter_")]
    if len(iter_keys) > 1:
        def pool(k: str) -> list[float]:
            return [v for s in per_seed.values() for v in s["rates"].get(k, [])]
        pooled["ttest_last_vs_first"] = _ttest(pool(iter_keys[0]), pool(iter_keys[-1]))
        if "final" in rate_keys:
            pooled["ttest_final_vs_first"] = _ttest(pool(iter_keys[0]), pool("final"))
    policies = [k for k in keys["eval_rate"] if k.startswith("policy_")]
    if len(policies) > 1:
        last = policies[-1]
        for against in [policies[0]] + [k for k in keys["eval_rate"] if not k.startswith("policy_")]:
            pooled[f"paired_eval_{last}_vs_{against}"] = _paired(per_seed, last, against)
    return {"seeds": seeds, "columns": keys, "per_seed": per_seed, "spread": spread, "pooled": pooled}


def format_table(table: dict[str, Any]) -> str:
    """``seed_table`` as text: a line per seed, then mean ± standard deviation."""
    cols = table["columns"]
    head = ["seed"] + [f"rate {k}" for k in cols["rate"]]
    evaluated = any(v is not None for s in table["per_seed"].values() for v in s["eval_rate"].values())
    if evaluated:
        head += [f"eval {k}" for k in cols["eval_rate"]] + [f"alone {k}" for k in cols["alone_m"]]
    split = any(v is not None for s in table["per_seed"].values()
                for v in s.get("eval_unseen_rows", {}).values())
    if split:
        head += [f"{where} {k}" for where in ("train rows", "unseen rows") for k in cols["eval_rate"]]

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f} %"

    def metres(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f} m"

    lines = [head]
    for seed, s in table["per_seed"].items():
        line = [seed] + [pct(s["rate"][k]) for k in cols["rate"]]
        if evaluated:
            line += [pct(s["eval_rate"][k]) for k in cols["eval_rate"]]
            line += [metres(s["alone_m"][k]) for k in cols["alone_m"]]
        if split:
            line += [pct(s[w][k]) for w in SPLIT for k in cols["eval_rate"]]
        lines.append(line)
    sp = table["spread"]

    def both(d: dict[str, Any], fmt: Any) -> str:
        return "-" if d["mean"] is None else f"{fmt(d['mean'])} ± {fmt(d['std']).split()[0]}"

    line = ["mean ± sd"] + [both(sp["rate"][k], pct) for k in cols["rate"]]
    if evaluated:
        line += [both(sp["eval_rate"][k], pct) for k in cols["eval_rate"]]
        line += [both(sp["alone_m"][k], metres) for k in cols["alone_m"]]
    if split:
        line += [both(sp[w][k], pct) for w in SPLIT for k in cols["eval_rate"]]
    lines.append(line)
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    text = ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in lines]
    for name, res in table["pooled"].items():
        if res is None:
            continue
        if name.startswith("paired_eval_"):
            a, b = name.removeprefix("paired_eval_").split("_vs_")
            text.append(f"pooled over seeds, paired over {res['n']} evaluation flights, {a} less {b}: "
                        f"{100 * res['mean_difference']:+.1f} points, t = {res['t']:.3f}, p = {res['p']:.4f}")
        else:
            text.append(f"pooled over seeds, Welch {name.replace('_', ' ')}: t = {res['t']:.3f}, "
                        f"p = {res['p']:.4f}")
    return "\n".join(text)
