"""Evaluation flights of every fitted policy (``eval_flights``) and the seed sweep."""

import dataclasses
import json

import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.imitation import quick_profile, run_dagger, tiny_profile
from orchardnav.imitation.plan import eval_specs, flight_specs
from orchardnav.imitation.seeds import _paired, format_table, run_seeds, seed_table

pytestmark = pytest.mark.filterwarnings("ignore:no validation set")


def test_every_policy_flies_the_same_evaluation_flights_and_no_training_flight():
    profile = dataclasses.replace(quick_profile(), eval_flights=18)
    specs = [eval_specs(profile, k, "r") for k in (0, 1, 3)]
    assert all([(s.key, s.conditions, s.seed, s.mode) for s in x] ==
               [(s.key, s.conditions, s.seed, s.mode) for s in specs[0]] for x in specs)
    watched = [s for s in specs[0] if s.mode == "shared"]
    alone = [s for s in specs[0] if s.mode == "alone"]
    assert len(watched) == len(alone) == 18
    assert [(s.conditions, s.seed) for s in watched] == [(s.conditions, s.seed) for s in alone]
    training = {s.seed for k in (0, 1, 2, 3, "final") for s in flight_specs(profile, k, "r")}
    assert not training & {s.seed for s in watched}
    # The training rows and the unseen ones, three seasons: every row is flown in every season,
    # not one season a row.
    rows = profile.eval_rows
    assert set(rows) > set(profile.rows)
    watched = [s for s in eval_specs(dataclasses.replace(profile, eval_flights=3 * len(rows)), 0, "r")
               if s.mode == "shared"]
    assert {(s.conditions.row, s.conditions.season) for s in watched} == {
        (r, season) for r in rows for season in profile.seasons}
    assert specs[1][0].iteration == 1


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("sweep")
    # Row 2 is the tiny profile's training row, row 3 one it never trains on.
    profile = dataclasses.replace(tiny_profile(), eval_flights=2, eval_rows=(2, 3),
                                  eval_reference=("builtin:straight",))
    return workdir, profile, run_seeds(workdir, profile, [0, 1], workers=1, progress=False)


def test_each_fitted_policy_is_flown_watched_and_alone(sweep):
    workdir, profile, _ = sweep
    for k in (0, 1):
        doc = json.loads((workdir / "seed_0" / f"iter_{k}" / "eval" / "metrics.json").read_text())
        assert doc["watched"]["flights"] == doc["alone"]["flights"] == 2
        modes = {f["key"].rsplit("-", 1)[1] for f in doc["flights"]}
        assert modes == {"watched", "alone"}
        assert all(0 < d <= profile.conditions.row_length + 2 for d in doc["alone"]["distances_m"])
    summary = json.loads((workdir / "seed_0" / "summary.json").read_text())
    assert all(r["alone_distance_m"] is not None for r in summary["iterations"])
    # One flight in the training row, one in the unseen row: each rate is its flight's.
    for r in summary["iterations"][:2]:
        assert [r["eval_rate_training_rows"], r["eval_rate_unseen_rows"]] == pytest.approx(
            r["eval_intervention_rates"])


def test_the_reference_flies_the_watched_evaluation_flights_once(sweep):
    workdir, profile, _ = sweep
    doc = json.loads((workdir / "seed_0" / "reference" / "straight" / "metrics.json").read_text())
    assert doc["controller"] == "builtin:straight" and doc["watched"]["flights"] == 2 and "alone" not in doc
    policy = json.loads((workdir / "seed_0" / "iter_0" / "eval" / "metrics.json").read_text())
    same = [(f["row"], f["season"], f["time_of_day"], f["weather"]) for f in policy["flights"]
            if f["key"].endswith("watched")]
    assert [(f["row"], f["season"], f["time_of_day"], f["weather"]) for f in doc["flights"]] == same
    ref = json.loads((workdir / "seed_0" / "summary.json").read_text())["references"]["builtin:straight"]
    assert ref["eval_intervention_rates"] == doc["watched"]["intervention_rates"]


def test_the_sweep_tables_each_seed_and_their_spread(sweep):
    workdir, profile, table = sweep
    assert table == seed_table(workdir, [0, 1]) == json.loads((workdir / "seeds.json").read_text())
    assert (workdir / "seeds.png").is_file()
    rates = [table["per_seed"][s]["rate"]["iter_1"] for s in ("0", "1")]
    spread = table["spread"]["rate"]["iter_1"]
    assert spread["mean"] == pytest.approx(sum(rates) / 2) and spread["n"] == 2
    assert table["columns"]["alone_m"] == ["policy_0", "policy_1"]
    # A seed's run is the same as the loop run alone with that seed.
    alone = run_dagger(workdir / "single", dataclasses.replace(profile, seed=1), workers=1, progress=False)
    assert alone["iterations"][1]["intervention_rate"] == table["per_seed"]["1"]["rate"]["iter_1"]
    text = format_table(table)
    assert "mean ± sd" in text and "alone policy_1" in text and "unseen rows policy_1" in text
    # Paired over both seeds' evaluation flights: the last policy against the first, and against
    # the reference, each difference that of the per-flight rates.
    rates = {s: table["per_seed"][s]["eval_rates"] for s in ("0", "1")}
    diffs = [a - b for r in rates.values() for a, b in zip(r["policy_1"], r["policy_0"], strict=True)]
    paired = table["pooled"]["paired_eval_policy_1_vs_policy_0"]
    assert paired == (_paired(table["per_seed"], "policy_1", "policy_0"))
    assert paired is None or (paired["n"] == 4 and paired["mean_difference"] == pytest.approx(np.mean(diffs)))
    assert "paired_eval_policy_1_vs_builtin:straight" in table["pooled"]


def test_the_paired_test_pools_every_seeds_flights_in_order():
    per_seed = {"0": {"eval_rates": {"policy_3": [0.1, 0.0], "policy_0": [0.3, 0.1]}},
                "1": {"eval_rates": {"policy_3": [0.05, 0.2], "policy_0": [0.25, 0.3]}}}
    res = _paired(per_seed, "policy_3", "policy_0")
    assert res["n"] == 4 and res["mean_difference"] == pytest.approx(-0.15)
    assert res["t"] < 0 and 0 < res["p"] < 0.05
    per_seed["1"]["eval_rates"]["policy_0"] = [0.25]  # another number of flights: no pairs
    assert _paired(per_seed, "policy_3", "policy_0") is None


def test_a_sweep_of_unfinished_or_repeated_seeds_is_refused(sweep, tmp_path):
    workdir, profile, _ = sweep
    with pytest.raises(OrchardNavError, match="seed 7 has not finished"):
        seed_table(workdir, [0, 7])
    with pytest.raises(OrchardNavError, match="distinct"):
        run_seeds(tmp_path, profile, [1, 1])
