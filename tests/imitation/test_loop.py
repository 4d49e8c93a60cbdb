"""The imitation loop: a tiny profile (one short row, one iteration) end to end, resume, refusal."""

import dataclasses
import json

import numpy as np
import pytest

from orchardnav.config import load_yaml
from orchardnav.data.reader import FlightDataset
from orchardnav.errors import OrchardNavError
from orchardnav.imitation import (
    PROFILE_FILE,
    DaggerProfile,
    aggregate,
    condition_plan,
    flight_specs,
    get_profile,
    label,
    paper_profile,
    quick_profile,
    run_dagger,
    tiny_profile,
)
from orchardnav.imitation.plan import labelled
from orchardnav.imitation.profile import with_schedule
from orchardnav.keys import PILOT

pytestmark = pytest.mark.filterwarnings("ignore:no validation set")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("dagger") / "w"
    summary = run_dagger(workdir, tiny_profile(), workers=1, progress=False)
    return workdir, summary


def test_tiny_loop_runs_end_to_end(tiny_run):
    workdir, summary = tiny_run
    assert [r["iteration"] for r in summary["iterations"]] == [0, 1]
    for k in (0, 1):
        here = workdir / f"iter_{k}"
        assert (here / "policy" / "model.safetensors").is_file()
        assert list((here / "maps").glob("*.png"))
        doc = json.loads((here / "metrics.json").read_text())
        assert doc["iteration"] == k and doc["flights"]
    assert (workdir / "iter_0" / "vae" / "model.safetensors").is_file()
    it1 = json.loads((workdir / "iter_1" / "metrics.json").read_text())
    r = it1["rollouts"]
    assert r["intervention_rate"] == pytest.approx(r["pilot_ticks"] / r["ticks"])
    assert len(r["intervention_rates"]) == r["flights"] == 1
    assert (workdir / "summary.json").is_file() and (workdir / "intervention_rate.png").is_file()
    assert load_yaml(DaggerProfile, workdir / PROFILE_FILE) == tiny_profile()


def test_dataset_holds_every_tick_labelled_by_who_flew(tiny_run):
    workdir, _ = tiny_run
    ds = FlightDataset(workdir / "dataset")
    assert len(ds.episode_ids) == 2 and sorted(e.meta.iteration for e in ds.episodes) == [0, 1]
    ticks = ds.ticks()
    it0 = ticks[ticks["iteration"] == 0]
    assert (it0["controlled_by"] == PILOT).all()
    agg = json.loads((workdir / "iter_1" / "aggregate.json").read_text())
    it1 = ticks[ticks["iteration"] == 1]
    assert agg["demonstrations"] == int((it1["controlled_by"] == PILOT).sum())
    assert not (workdir / "iter_0" / "shards").exists()


def test_rerun_of_a_finished_workdir_changes_nothing(tiny_run):
    workdir, summary = tiny_run
    before = {p: p.stat().st_mtime_ns for p in workdir.rglob("*") if p.is_file()}
    assert run_dagger(workdir, tiny_profile(), workers=1, progress=False) == summary
    after = {p: p.stat().st_mtime_ns for p in workdir.rglob("*") if p.is_file()}
    assert before == after


def test_another_profile_on_the_same_workdir_is_refused(tiny_run):
    workdir, _ = tiny_run
    other = get_profile("tiny", iterations=2)
    with pytest.raises(OrchardNavError, match="iterations"):
        run_dagger(workdir, other, workers=1, progress=False)


def test_a_cut_iteration_resumes_without_flying_again(tiny_run, tmp_path):
    import shutil

    workdir, summary = tiny_run
    copy = tmp_path / "w"
    shutil.copytree(workdir, copy)
    # Cut after the flights of iteration 1 were flown and aggregated, before the fit ended.
    for name in ("summary.json", "iter_1/metrics.json", "iter_1/fit.json"):
        (copy / name).unlink()
    shutil.rmtree(copy / "iter_1" / "policy")
    flights = copy / "iter_1" / "flights" / "it1-r2-0.json"
    stamp = flights.stat().st_mtime_ns
    again = run_dagger(copy, tiny_profile(), workers=1, progress=False)
    assert flights.stat().st_mtime_ns == stamp
    assert len(FlightDataset(copy / "dataset").episode_ids) == 2
    assert again["iterations"][1]["intervention_rate"] == summary["iterations"][1]["intervention_rate"]


def test_aggregate_adds_each_flight_once(tiny_run, tmp_path):
    from orchardnav.eval.rollout import load_result

    workdir, _ = tiny_run
    res = load_result(workdir / "iter_1", "it1-r2-0")
    ids = aggregate(workdir, [res])  # already in: found by its flight tag, nothing added
    assert ids == json.loads((workdir / "iter_1" / "aggregate.json").read_text())["episodes"]
    assert len(FlightDataset(workdir / "dataset").episode_ids) == 2
    counts = label(tiny_profile(), [res])
    assert counts["demonstrations"] == int(res.pilot.sum())
    assert counts["frames"] == len(res.pilot)


def test_vae_only_flights_give_demonstrations_only_when_labelled():
    profile = dataclasses.replace(tiny_profile(), label_vae_flights=False)
    assert labelled(profile, ("flight:it0-r2-0",))
    assert not labelled(profile, ("vae-only",))
    assert labelled(dataclasses.replace(profile, label_vae_flights=True), ("vae-only",))
    assert quick_profile().label_vae_flights and not paper_profile().label_vae_flights


def test_profiles_plan_the_papers_scale():
    paper = paper_profile()
    specs0 = flight_specs(paper, 0, None)
    assert len(specs0) == 30 and sum("vae-only" not in s.tags for s in specs0) == 6
    assert {s.conditions.row for s in specs0} == set(range(6))
    assert {s.conditions.season for s in specs0} <= {"summer", "autumn", "winter"}
    assert len({(s.conditions.season, s.conditions.time_of_day, s.conditions.weather) for s in specs0}) > 5
    specs1 = flight_specs(paper, 1, "run")
    assert len(specs1) == 6 and all(s.mode == "shared" for s in specs1)
    assert len({s.seed for s in specs0 + specs1}) == 36
    assert paper.iterations == 3 and quick_profile().iterations == 3
    ticks_per_flight = (73.15 + 2.0) / paper.conditions.speed * paper.sim.ctrl_hz
    assert 100_000 < 30 * ticks_per_flight < 120_000  # ≈110k VAE images
    assert 20_000 < 6 * ticks_per_flight < 26_000  # ≈24k initial demonstrations
    # The quick profile's VAE, as the paper's, reads five times the demonstrations' frames,
    # from every season though the demonstrations fly summer and autumn only.
    quick0 = flight_specs(quick_profile(), 0, None)
    vae_only = [s for s in quick0 if "vae-only" in s.tags]
    assert (len(quick0), len(vae_only)) == (30, 24)
    assert {s.conditions.season for s in vae_only} == set(quick_profile().seasons)
    assert {s.conditions.season for s in quick0 if not s.tags} == {"summer", "autumn"}


def test_profile_checks_its_fields():
    with pytest.raises(OrchardNavError):
        get_profile("tiny", controller="nope")
    with pytest.raises(OrchardNavError, match="unknown profile"):
        get_profile("huge")


def test_flights_of_an_iteration_are_deterministic():
    a, b = flight_specs(quick_profile(), 2, "r"), flight_specs(quick_profile(), 2, "r")
    assert a == b
    assert np.unique([s.key for s in a]).size == len(a)


def test_every_iteration_flies_new_flights_in_the_iterations_seasons():
    profile = quick_profile()
    by_iteration = [flight_specs(profile, k, "r") for k in (1, 2, 3, "final")]
    seeds = [s.seed for specs in by_iteration for s in specs]
    demo_seeds = {s.seed for s in flight_specs(profile, 0, None)}
    assert len(set(seeds)) == len(seeds) and not demo_seeds & set(seeds)
    assert all([s.conditions.row for s in specs] == list(profile.rows) for specs in by_iteration)
    # The paper's schedule: demonstrations in summer and autumn, the iterations in autumn and winter.
    assert {s.conditions.season for s in flight_specs(profile, 0, None) if not s.tags} == {"summer", "autumn"}
    assert all({s.conditions.season for s in specs} == {"autumn", "winter"} for specs in by_iteration)
    # A row is flown in the other season by the next iteration.
    assert [s.conditions.season for s in by_iteration[0]] != [s.conditions.season for s in by_iteration[1]]
    everywhere = with_schedule(profile, "all")
    assert {s.conditions.season for s in flight_specs(everywhere, 0, None)} == set(profile.seasons)


def test_replayed_flights_are_the_same_every_iteration():
    profile = dataclasses.replace(quick_profile(), replay_flights=True, iteration_seasons=())
    by_iteration = [flight_specs(profile, k, "r") for k in (1, 2, 3, "final")]
    fields = [[(s.conditions, s.seed) for s in specs] for specs in by_iteration]
    assert all(f == fields[0] for f in fields)
    # Conditions vary across the rows: every season, and no (season, time, weather) twice.
    assert {s.conditions.season for s in by_iteration[0]} == set(profile.seasons)
    c = [s.conditions for s in by_iteration[0]]
    conditions = {(x.season, x.time_of_day, x.weather) for x in c}
    assert len(conditions) == len(profile.rows)


def test_condition_plan_takes_the_seasons_in_turn():
    plan = condition_plan(quick_profile(), 18, [0, 0])
    assert [c[0] for c in plan[:3]] == ["summer", "autumn", "winter"]
    assert len(set(plan)) == 18  # 3 seasons × 3 times × 2 weathers, none repeated
    shifted = condition_plan(quick_profile(), 3, [0, 0], start=1)
    assert [c[0] for c in shifted] == ["autumn", "winter", "summer"]


def test_a_row_flown_again_is_flown_in_another_season():
    profile = dataclasses.replace(quick_profile(), rollout_flights_per_row=3, iteration_seasons=())
    for replay in (False, True):
        specs = flight_specs(dataclasses.replace(profile, replay_flights=replay), 1, "r")
        for row in profile.rows:
            seasons = [s.conditions.season for s in specs if s.conditions.row == row]
            assert sorted(seasons) == sorted(profile.seasons), (row, seasons)
    # One flight a row, replayed: the plan it always had.
    replayed = dataclasses.replace(quick_profile(), replay_flights=True, iteration_seasons=())
    one = flight_specs(replayed, 1, "r")
    assert [s.conditions.season for s in one] == ["summer", "autumn", "winter"] * 2


def test_a_schedule_is_named_and_checked():
    with pytest.raises(OrchardNavError, match="one of paper, all"):
        with_schedule(quick_profile(), "spring")
    with pytest.raises(ValueError, match="demo_seasons must be among"):
        dataclasses.replace(quick_profile(), demo_seasons=("spring",))
    with pytest.raises(ValueError, match="eval_reference"):
        dataclasses.replace(quick_profile(), eval_reference=("runs/x",))


def test_the_papers_policy_fitting_is_one_call_away():
    from orchardnav.imitation.profile import paper_policy

    quick, paper = quick_profile(), paper_policy(quick_profile())
    assert quick.policy.model.ensemble == 5 and quick.policy.trainer.val_fraction == 0.0
    assert paper.policy.model.ensemble == 1
    assert (paper.policy.trainer.val_fraction, paper.policy.trainer.patience) == (0.1, 5)
    # Nothing else changes: the flights, the VAE, the evaluation.
    assert dataclasses.replace(paper, policy=quick.policy) == quick


def test_with_camera_keeps_the_kl_weight_per_pixel():
    from orchardnav.imitation.profile import QUICK_SIDE, with_camera

    quick = quick_profile()
    assert quick.sim.image_width == quick.vae.model.image_size == QUICK_SIDE == 96
    assert quick.vae.beta == pytest.approx(3.0 * (96 / 128) ** 2)
    small = with_camera(quick, 64)
    assert (small.sim.image_width, small.sim.image_height, small.vae.model.image_size) == (64, 64, 64)
    assert small.vae.beta == pytest.approx(0.75)  # the quick profile of before
    assert dataclasses.replace(small, sim=quick.sim, vae=quick.vae) == quick  # nothing else
