"""Evaluation flights of every fitted policy (``eval_flights``) and the seed sweep."""

import dataclasses
import json

import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.imitation import quick_profile, run_dagger, tiny_profile
from orchardnav.imitation.plan import eval_specs, flight_specs
from orchardnav.imitation.seeds import format_table, run_seeds, seed_table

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
    # Six rows, three seasons: every row is flown in every season, not one season a row.
    assert {(s.conditions.row, s.conditions.season) for s in watched} == {
        (r, season) for r in profile.rows for season in profile.seasons}
    assert specs[1][0].iteration == 1


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("sweep")
    profile = dataclasses.replace(tiny_profile(), eval_flights=2)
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
    assert "mean ± sd" in text and "alone policy_1" in text


def test_a_sweep_of_unfinished_or_repeated_seeds_is_refused(sweep, tmp_path):
    workdir, profile, _ = sweep
    with pytest.raises(OrchardNavError, match="seed 7 has not finished"):
        seed_table(workdir, [0, 7])
    with pytest.raises(OrchardNavError, match="distinct"):
        run_seeds(tmp_path, profile, [1, 1])
