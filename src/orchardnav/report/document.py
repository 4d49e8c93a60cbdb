"""The reproduction's results as ``report.json``, ``report.md`` and figures, from the seeds' files.

Everything is read back from what `report.run` saved (loop metrics, flight results, latency and
histogram JSON), never from live objects, so a report can be redrawn from a finished workdir.
Per-flight values are pooled over the seeds for the tables, figures and t-tests; the spread
across seeds of each headline number is reported beside them (`seed_spread`).

``report.json`` (a flat document; every number a plain float, None where undefined):

* ``profile``, ``seeds``, ``controllers``;
* ``intervention_rate``: controller → iteration → `sample_summary` of the per-flight rates
  (``values``, ``n``, ``mean``, ``std``, ``ci95``) and ``per_seed`` means;
* ``ttests``: baseline → iteration → ``t``, ``p``, ``dof``, ``test`` (Student's), ``welch``
  (the same for Welch's) and ``paper`` (its t and p); t > 0 when the baseline's rate is higher;
* ``distance_before_failure``: ``training_rows``, ``unseen_rows``, and each unseen orchard
  (``walnut``, ``almond``) → controller → `sample_summary` of the per-flight distances, m;
* ``speeds``: controller → speed (m/s) → `sample_summary` of the per-flight distances, m;
* ``processing_time_ms``: controller → ``mean``, ``std``, ``median``, ``p99`` on its deployed
  ``backend`` (onnxruntime, or numpy for ross2013) at ``threads`` 1, ``source``, and every
  backend and thread count in ``by_backend``, from the seed where the median is least;
* ``command_histograms``: controller → ``bins``, ``pilot``, ``prediction``, ``intersection``;
* ``failures``: controller → `eval.failures.failure_summary` of its evaluation flights;
* ``reference``: the fly-straight reference (`report.reference`) pooled over the seeds:
  ``intervention_rate`` on the last iteration's training flights and ``distance_before_failure``
  per place, each a `sample_summary`; None unless every seed has flown it;
* ``beyond``: beyond the paper, ``monitor``: the risk monitor (`report.beyond.pooled_monitor`:
  per score the held-out AUC, share of take-overs foretold, median lead time and false alarms
  per 100 m over the seeds, and each seed's alarm); None unless every seed has judged one;
  ``memory``: the memory policy against the paper's in rows with gaps
  (`report.beyond.pooled_memory`); None unless every seed has flown them; ``mission``: the
  row-end detector and the whole-block mission (`report.beyond.pooled_mission`);
* ``seed_spread``: controller → ``final_intervention_rate`` and ``distance_before_failure_m``
  (per seed values, mean, std);
* ``wall_time_min``: seed → step group (``demonstrations``, ``loop <controller>``,
  ``evaluation``, ``processing time``, ``command histograms``) and ``total``, minutes of wall
  clock on the machine that ran it (from ``timings.json``; a seed without one is left out);
* ``power``: the smallest difference the iteration t-tests detect (Cohen's d, α = 0.1,
  power 0.8) at this profile's flights per iteration;
* ``paper``: the paper's numbers; ``claims``: each of the paper's claims, reproduced or not,
  with the numbers that decide it; ``figures``: the PNG files beside the report.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from orchardnav.config import to_dict
from orchardnav.eval.failures import failure_summary
from orchardnav.eval.metrics import (
    detectable_effect,
    distance_before_failure,
    sample_summary,
    student_ttest,
    welch_ttest,
)
from orchardnav.eval.plots import failure_examples, failure_figure, trajectory_figure
from orchardnav.eval.rollout import FlightResult, load_result
from orchardnav.imitation.loop import write_json
from orchardnav.imitation.plan import flight_specs, iteration_dir
from orchardnav.report.beyond import pooled_memory, pooled_mission, pooled_monitor
from orchardnav.report.figures import distance_bars, prediction_histograms, rate_boxplot, speed_plot
from orchardnav.report.plan import PLACES, section_specs, sections
from orchardnav.report.profile import ReproduceProfile
from orchardnav.report.reference import REFERENCE_FILE
from orchardnav.report.run import (
    EVAL_DIR,
    HISTOGRAMS_FILE,
    LATENCY_FILE,
    TIMINGS_FILE,
    controller_runs,
    loop_profile,
    read_json,
    seed_dir,
)

REPORT_JSON = "report.json"
REPORT_MD = "report.md"

PAPER: dict[str, Any] = {
    "final_intervention_rate": "VAE controller below 10 % after three iterations",
    "ttests": {
        "ross2013": {
            "1": {"t": 1.3125, "p": 0.2058},
            "2": {"t": 3.3187, "p": 0.00507},
            "3": {"t": 3.7547, "p": 0.00274},
        },
        "dronet": {
            "1": {"t": 2.8887, "p": 0.00941},
            "2": {"t": 3.1981, "p": 0.00644},
            "3": {"t": 1.9527, "p": 0.07458},
        },
    },
    "ttest_dof": {"ross2013": {"1": 18, "2": 14, "3": 12}, "dronet": {"1": 19, "2": 14, "3": 12}},
    "processing_time_ms": {
        "ross2013": {"mean": 34.10, "std": 4.13},
        "dronet": {"mean": 2.43, "std": 0.17},
        "vae": {"mean": 2.85, "std": 0.19},
    },
    "processing_time_hardware": "Jetson Xavier NX, TensorRT",
    "distance_before_failure": "VAE controller farthest in training rows, unseen rows, walnut and almond",
    "speeds": "VAE controller farthest at 0.8 and 1.0 m/s",
}
"""The paper's numbers and claims (its t-test table, processing-time table and Sec. 5.2); its
distances are in figures only. ``ttest_dof`` is the integer dof at which each (t, p) pair
reproduces to its printed digits with Student's test (``docs/reproduce.md``)."""


def _clean(doc: Any) -> Any:
    """``doc`` with NaN and infinities as None (JSON has neither)."""
    if isinstance(doc, float):
        return doc if math.isfinite(doc) else None
    if isinstance(doc, dict):
        return {str(k): _clean(v) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [_clean(v) for v in doc]
    return doc


# -- reading the seeds' files ----------------------------------------------------------------------


def loop_rates(
    workdir: Path, profile: ReproduceProfile, seed: int, controller: str
) -> dict[str, list[float]]:
    """Per iteration 1…N: the per-flight intervention rates of ``controller``'s training flights."""
    out = {}
    for k in range(1, profile.loop.iterations + 1):
        doc = read_json(iteration_dir(seed_dir(workdir, seed) / controller, k) / "metrics.json")
        out[str(k)] = [float(v) for v in doc["rollouts"]["intervention_rates"]]
    return out


def loop_flights(
    workdir: Path, profile: ReproduceProfile, seed: int, controller: str, k: int
) -> list[FlightResult]:
    """The training flights of ``controller``'s loop at iteration ``k``."""
    loop_dir = seed_dir(workdir, seed) / controller
    out_dir = iteration_dir(loop_dir, k)
    specs = flight_specs(loop_profile(profile, controller, seed), k, None if k == 0 else out_dir)
    return [_load(out_dir, s.key) for s in specs]


def section_flights(
    workdir: Path, profile: ReproduceProfile, seed: int, experiment: str, part: str, controller: str
) -> list[FlightResult]:
    """The evaluation flights of one section by ``controller``."""
    run = controller_runs(workdir, profile, seed)[controller]
    out_dir = seed_dir(workdir, seed) / EVAL_DIR / experiment / part / controller
    return [_load(out_dir, s.key) for s in section_specs(profile, seed, experiment, part, controller, run)]


def _load(out_dir: Path, key: str) -> FlightResult:
    result = load_result(out_dir, key)
    if result is None:
        raise FileNotFoundError(f"{out_dir}/flights/{key}.json: missing (has the run finished?)")
    return result


def _distances(results: list[FlightResult]) -> list[float]:
    return [distance_before_failure(r.metrics) for r in results]


# -- the document ------------------------------------------------------------------------------------


def build_report(workdir: str | Path, profile: ReproduceProfile, seeds: list[int]) -> dict[str, Any]:
    """``report.json``'s document (the module's docstring) from the finished seeds in ``workdir``."""
    workdir = Path(workdir)
    trained, flying = profile.trained, profile.controllers
    iterations = [str(k) for k in range(1, profile.loop.iterations + 1)]
    rates = {c: {it: [] for it in iterations} for c in trained}
    per_seed_rate: dict[str, dict[str, dict[str, float | None]]] = {
        c: {it: {} for it in iterations} for c in trained
    }
    dist: dict[str, dict[str, list[float]]] = {}
    per_seed_dist: dict[str, dict[str, list[float]]] = {c: {} for c in flying}
    speeds: dict[str, dict[str, list[float]]] = {c: {} for c in trained}
    evaluated: dict[str, list[FlightResult]] = {c: [] for c in flying}
    latency: dict[str, list[dict]] = {c: [] for c in flying}
    hists: dict[str, list[dict]] = {c: [] for c in trained}
    for seed in seeds:
        for c in trained:
            for it, values in loop_rates(workdir, profile, seed, c).items():
                rates[c][it] += values
                per_seed_rate[c][it][str(seed)] = sample_summary(values)["mean"]
        for experiment, part, ctrls in sections(profile):
            for c in ctrls:
                results = section_flights(workdir, profile, seed, experiment, part, c)
                evaluated[c] += results
                values = _distances(results)
                if experiment == "speeds":
                    speeds[c].setdefault(part, []).extend(values)
                else:
                    dist.setdefault(part, {}).setdefault(c, []).extend(values)
                    if experiment == "distance":
                        per_seed_dist[c].setdefault(str(seed), []).extend(values)
        lat = read_json(seed_dir(workdir, seed) / LATENCY_FILE)
        for c in flying:
            latency[c].append(lat[c])
        hist = read_json(seed_dir(workdir, seed) / HISTOGRAMS_FILE)
        for c in trained:
            hists[c].append(hist[c])
    doc: dict[str, Any] = {
        "profile": profile.name,
        "seeds": seeds,
        "controllers": list(flying),
        "intervention_rate": {
            c: {it: {**sample_summary(rates[c][it]), "per_seed": per_seed_rate[c][it]} for it in iterations}
            for c in trained
        },
        "ttests": {
            b: {
                it: _ttests(rates[b][it], rates["vae"][it], PAPER["ttests"].get(b, {}).get(it))
                for it in iterations
            }
            for b in trained
            if b != "vae"
        },
        "distance_before_failure": {
            part: {c: sample_summary(v) for c, v in by_c.items()} for part, by_c in dist.items()
        },
        "speeds": {c: {s: sample_summary(v) for s, v in by_s.items()} for c, by_s in speeds.items()},
        "processing_time_ms": {c: processing_time(latency[c]) for c in flying},
        "command_histograms": {c: _pooled_histogram(hists[c]) for c in trained},
        "failures": {c: failure_summary(evaluated[c]) for c in flying},
        "reference": pooled_reference(workdir, seeds),
        "beyond": {"monitor": pooled_monitor(workdir, seeds), "memory": pooled_memory(workdir, seeds),
                   "mission": pooled_mission(workdir, seeds)},
        "seed_spread": _seed_spread(per_seed_rate, per_seed_dist, iterations[-1]),
        "wall_time_min": wall_times(workdir, seeds),
        "power": _power(profile),
        "paper": PAPER,
        "profile_settings": to_dict(profile),
    }
    doc["claims"] = claims(doc)
    return _clean(doc)


def pooled_reference(workdir: Path, seeds: list[int]) -> dict[str, Any] | None:
    """The seeds' fly-straight references (``reference.json``) with their flights pooled; None
    unless every seed has one."""
    paths = [seed_dir(workdir, seed) / REFERENCE_FILE for seed in seeds]
    if not paths or not all(p.is_file() for p in paths):
        return None
    refs = [read_json(p) for p in paths]
    places = list(refs[0]["distance_before_failure"])
    return {
        "intervention_rate": sample_summary([v for r in refs for v in r["intervention_rate"]["values"]]),
        "distance_before_failure": {
            part: sample_summary([v for r in refs for v in r["distance_before_failure"][part]["values"]])
            for part in places
        },
    }


def wall_times(workdir: Path, seeds: list[int]) -> dict[str, dict[str, float]]:
    """Minutes each seed's steps took, grouped (``wall_time_min`` of the module's docstring)."""
    out: dict[str, dict[str, float]] = {}
    for seed in seeds:
        path = seed_dir(workdir, seed) / TIMINGS_FILE
        if not path.is_file():
            continue
        groups: dict[str, float] = {}
        for step, seconds in read_json(path).items():
            first, _, rest = step.partition(" ")
            group = (f"loop {first}" if rest.startswith("iteration") else
                     "evaluation" if first == "evaluation" else step)
            groups[group] = groups.get(group, 0.0) + seconds / 60
        rounded = {k: round(v, 1) for k, v in groups.items()}
        out[str(seed)] = {**rounded, "total": round(sum(rounded.values()), 1)}  # adds up as shown
    return out


def _ttests(baseline: list[float], vae: list[float], paper: dict | None) -> dict[str, Any]:
    """Student's and Welch's t-test of the baseline's per-flight rates against the VAE's."""
    if len(baseline) < 2 or len(vae) < 2:
        return {"t": None, "p": None, "dof": None, "test": "student", "welch": None, "paper": paper}
    return {
        **student_ttest(baseline, vae),
        "test": "student",
        "welch": welch_ttest(baseline, vae),
        "paper": paper,
    }


DEPLOYED = ("onnxruntime", "numpy", "torch")
"""The backend a controller's processing time is reported on, first available first: the
runtime a drone flies (`orchardnav.deploy`); ross2013 has only numpy."""


def processing_time(entries: list[dict]) -> dict[str, Any]:
    """The controller on its deployed backend (`DEPLOYED`) at one thread (the paper's Jetson ran
    one stream), from the seed where that median is least (other work on the machine only ever
    adds time), with every backend and thread count of that seed kept. A ``latency.json`` of
    the torch path alone (``threads_N`` at the top) is read as that one backend."""
    seeds = [{e["threads_1"]["backend"]: e} if any(k.startswith("threads_") for k in e) else e
             for e in entries]
    backend = next(b for b in (*DEPLOYED, *seeds[0]) if b in seeds[0])
    first = min((e for e in seeds if backend in e), key=lambda e: e[backend]["threads_1"]["median_ms"])
    one = first[backend]["threads_1"]
    return {
        "mean": one["mean_ms"],
        "std": one["std_ms"],
        "median": one["median_ms"],
        "p99": one["p99_ms"],
        "backend": backend,
        "threads": 1,
        "source": "orchardnav.deploy.latency: 640×480 uint8 frame → command, batch 1",
        "by_backend": first,
    }


def _pooled_histogram(entries: list[dict]) -> dict[str, Any]:
    """The seeds' histograms summed, with the intersection of the sums."""
    from orchardnav.eval.metrics import histogram_intersection

    pilot = [sum(col) for col in zip(*(e["pilot"] for e in entries), strict=True)]
    pred = [sum(col) for col in zip(*(e["prediction"] for e in entries), strict=True)]
    inter = histogram_intersection(pilot, pred) if sum(pilot) and sum(pred) else None
    return {
        "bins": entries[0]["bins"],
        "pilot": pilot,
        "prediction": pred,
        "intersection": inter,
        "ticks": sum(int(e.get("ticks", 0)) for e in entries),
    }


def _seed_spread(per_seed_rate: dict, per_seed_dist: dict, last: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for c, by_seed in per_seed_dist.items():
        entry: dict[str, Any] = {}
        if c in per_seed_rate:
            entry["final_intervention_rate"] = _spread(list(per_seed_rate[c][last].values()))
        entry["distance_before_failure_m"] = _spread([sample_summary(v)["mean"] for v in by_seed.values()])
        out[c] = entry
    return out


def _spread(values: list[float | None]) -> dict[str, Any]:
    vals = [float(v) for v in values if v is not None]
    s = sample_summary(vals)
    return {"values": vals, "mean": s["mean"], "std": s["std"]}


def _power(profile: ReproduceProfile) -> dict[str, Any]:
    n = profile.loop.rollout_flights_per_row * len(profile.loop.rows)
    return {
        "flights_per_iteration": n,
        "alpha": 0.1,
        "power": 0.8,
        "detectable_effect_d": detectable_effect(n, alpha=0.1, power=0.8),
    }


def claims(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """Each of the paper's claims with whether the report's numbers reproduce it (None: not
    decidable from this report, e.g. a controller left out)."""
    out = []
    rate = doc["intervention_rate"].get("vae", {})
    last = list(rate)[-1] if rate else None
    if last is not None:
        m = rate[last]["mean"]
        out.append(
            {
                "claim": "The VAE controller's intervention rate falls below 10 % after the last iteration.",
                "reproduced": None if m is None else m < 0.10,
                "evidence": f"iteration {last}: mean {_pct(m)}, 95 % CI {_ci(rate[last]['ci95'], _pct)}",
            }
        )
    tt = doc["ttests"]
    if tt:
        lines, ok = [], True
        for b, by_it in tt.items():
            for it, res in by_it.items():
                if int(it) >= 2:
                    better = (doc["intervention_rate"]["vae"][it]["mean"] or 0) < (
                        doc["intervention_rate"][b][it]["mean"] or 0
                    )
                    sig = res["p"] is not None and res["p"] < 0.1
                    ok = ok and better and sig
                    lines.append(f"{b} iteration {it}: t = {_num(res['t'])}, p = {_num(res['p'], 4)}")
        out.append(
            {
                "claim": "The VAE controller beats both baselines with p < 0.1 from iteration 2 (Student).",
                "reproduced": ok if len(tt) == 2 and lines else None,
                "evidence": "; ".join(lines) or "no iteration ≥ 2 in this profile",
            }
        )
    dist = doc["distance_before_failure"]
    if len(doc["controllers"]) > 1:
        lines, ok = [], True
        for part, by_c in dist.items():
            means = {c: s["mean"] for c, s in by_c.items() if s["mean"] is not None}
            best = max(means, key=means.get) if means else None
            ok = ok and best == "vae"
            lines.append(f"{part}: farthest {best} ({_m(means.get(best))})")
        out.append(
            {
                "claim": "The VAE controller flies farthest before a failure in training rows, unseen rows "
                "and the unseen orchards.",
                "reproduced": ok,
                "evidence": "; ".join(lines),
            }
        )
        lines, ok = [], True
        for s in ("0.8", "1"):
            means = {c: by_s[s]["mean"] for c, by_s in doc["speeds"].items() if s in by_s}
            if means:
                best = max(means, key=lambda c: means[c] or 0.0)
                ok = ok and best == "vae"
                lines.append(f"{s} m/s: farthest {best} ({_m(means[best])})")
        out.append(
            {
                "claim": "The VAE controller holds up best at 0.8 and 1.0 m/s.",
                "reproduced": ok if lines else None,
                "evidence": "; ".join(lines),
            }
        )
    return out


# -- formatting --------------------------------------------------------------------------------------


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f} m"


def _num(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _ci(ci: list[float] | None, fmt) -> str:
    return "-" if not ci else f"[{fmt(ci[0]).split()[0]}, {fmt(ci[1])}]"


def draw_figures(
    workdir: Path, profile: ReproduceProfile, doc: dict[str, Any], out: Path | None = None
) -> list[str]:
    """The report's PNG files, drawn from ``workdir`` into ``out`` (default: ``workdir``, beside
    the report); returns their names."""
    names = []
    out = Path(out) if out is not None else Path(workdir)

    def save(name: str, draw) -> None:
        draw(out / name)
        names.append(name)

    rates = {c: {it: s["values"] for it, s in by_it.items()} for c, by_it in doc["intervention_rate"].items()}
    save("intervention_rate.png", lambda p: rate_boxplot(rates, p))
    dist = doc["distance_before_failure"]
    places = {part.replace("_", " "): {c: s["values"] for c, s in dist[part].items()} for part in PLACES}
    save("distance_before_failure.png", lambda p: distance_bars(places, p))
    orchards = {part: {c: s["values"] for c, s in dist[part].items()} for part in profile.orchards}
    save("unseen_orchards.png", lambda p: distance_bars(orchards, p))
    speeds = {c: {float(s): v["values"] for s, v in by_s.items()} for c, by_s in doc["speeds"].items()}
    save("speeds.png", lambda p: speed_plot(speeds, p))
    save("command_histograms.png", lambda p: prediction_histograms(doc["command_histograms"], p))
    save("failures.png", lambda p: failure_figure(doc["failures"], p))
    vae_flights = [
        r
        for e, part, flying in sections(profile)
        if "vae" in flying
        for r in section_flights(workdir, profile, doc["seeds"][0], e, part, "vae")
    ]
    save("failure_examples.png", lambda p: failure_examples(vae_flights, p))
    seed = doc["seeds"][0]
    last = profile.loop.iterations
    maps = [
        (
            f"trajectories_iter_{k}.png",
            f"VAE controller after iteration {k}, training rows",
            lambda k=k: loop_flights(workdir, profile, seed, "vae", k),
        )
        for k in sorted({1, last})
        if k >= 1
    ]
    maps.append(
        (
            "trajectories_unseen_rows.png",
            "VAE controller, unseen rows",
            lambda: section_flights(workdir, profile, seed, "distance", "unseen_rows", "vae"),
        )
    )
    for preset in profile.orchards:
        maps.append(
            (
                f"trajectories_{preset}.png",
                f"VAE controller, unseen {preset} orchard",
                lambda preset=preset: section_flights(workdir, profile, seed, "orchards", preset, "vae"),
            )
        )
    for name, title, flights in maps:
        save(
            name,
            lambda p, title=title, flights=flights: trajectory_figure(_most_takeovers(flights()), p, title),
        )
    return names


def _most_takeovers(results: list[FlightResult], n: int = 4) -> list[FlightResult]:
    """Up to ``n`` flights, those with take-overs first (the maps should show failures)."""
    return sorted(results, key=lambda r: -len(r.takeovers))[:n]


def write_report(
    workdir: str | Path, profile: ReproduceProfile, seeds: list[int], out: str | Path | None = None
) -> dict[str, Any]:
    """``report.json``, the figures and ``report.md`` of ``seeds``' finished runs in ``workdir``,
    written into ``out`` (default: ``workdir``); returns the document."""
    workdir = Path(workdir)
    out = Path(out) if out is not None else workdir
    out.mkdir(parents=True, exist_ok=True)
    doc = build_report(workdir, profile, seeds)
    doc["figures"] = draw_figures(workdir, profile, doc, out)
    write_json(out / REPORT_JSON, doc)
    from orchardnav.report.markdown import report_markdown

    tmp = out / f".{REPORT_MD}.tmp"
    tmp.write_text(report_markdown(doc))
    tmp.replace(out / REPORT_MD)
    return doc
