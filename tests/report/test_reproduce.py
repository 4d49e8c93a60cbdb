"""`orchardnav.report`: the tiny reproduction end to end, its plan, profile checks and claims."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.imitation import get_profile
from orchardnav.models.keras_dronet import WEIGHTS_ENV
from orchardnav.report.document import REPORT_JSON, REPORT_MD, claims
from orchardnav.report.plan import section_specs, sections
from orchardnav.report.profile import (
    PRETRAINED,
    REPRODUCE_QUICK_DRONET_EPOCHS,
    REPRODUCE_QUICK_VAE_EPOCHS,
    ReproduceProfile,
    get_reproduce_profile,
    tiny_reproduce,
)
from orchardnav.report.reference import REFERENCE_FILE
from orchardnav.report.run import DEMOS_DIR, ORDER_FILE, TIMINGS_FILE, run_reproduce, seed_dir, timed

WEIGHTS = Path(
    os.environ.get(
        WEIGHTS_ENV, Path(__file__).parents[2].parent / "shared/pretrained/dronet/model_weights.h5"
    )
)

SECTIONS = (
    "profile",
    "seeds",
    "intervention_rate",
    "ttests",
    "distance_before_failure",
    "speeds",
    "processing_time_ms",
    "command_histograms",
    "failures",
    "seed_spread",
    "claims",
    "paper",
    "power",
    "wall_time_min",
    "reference",
    "beyond",
    "figures",
)


def _tiny() -> ReproduceProfile:
    """The tiny profile, with ``dronet-pretrained`` where DroNet's weights are at hand."""
    if WEIGHTS.is_file():
        return dataclasses.replace(tiny_reproduce(), dronet_weights=str(WEIGHTS))
    return dataclasses.replace(tiny_reproduce(), controllers=("vae", "ross2013", "dronet"))


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("reproduce") / "w"
    profile = _tiny()
    doc = run_reproduce(workdir, profile, seeds=1, workers=1, progress=False)
    return workdir, profile, doc


def test_report_json_has_every_section(tiny_report) -> None:
    workdir, profile, doc = tiny_report
    saved = json.loads((workdir / REPORT_JSON).read_text())
    assert saved == json.loads(json.dumps(doc))
    assert set(SECTIONS) <= set(saved)
    trained = ["vae", "ross2013", "dronet"]
    assert list(saved["intervention_rate"]) == trained
    assert set(saved["intervention_rate"]["vae"]) == {"1"}
    rates = saved["intervention_rate"]["vae"]["1"]
    assert rates["n"] == 2 and all(0.0 <= v <= 1.0 for v in rates["values"])
    for b in ("ross2013", "dronet"):
        t = saved["ttests"][b]["1"]
        assert t["test"] == "student" and set(t["welch"]) >= {"t", "p", "dof"} and t["paper"]["t"] > 0
    dist = saved["distance_before_failure"]
    assert set(dist) == {"training_rows", "unseen_rows", "walnut"}
    assert set(dist["unseen_rows"]) == set(profile.controllers)  # the pre-trained one too
    assert set(dist["walnut"]) == set(trained)
    assert all(v >= 0 for s in dist["training_rows"].values() for v in s["values"])
    assert set(saved["speeds"]["vae"]) == {"0.6", "1"}
    for c in profile.controllers:
        lat = saved["processing_time_ms"][c]
        assert lat["median"] > 0 and lat["backend"] in ("onnxruntime", "numpy")
        assert saved["failures"][c]["flights"] > 0
    assert saved["processing_time_ms"]["ross2013"]["backend"] == "numpy"
    vae_time = saved["processing_time_ms"]["vae"]
    assert vae_time["backend"] == "onnxruntime" and set(vae_time["by_backend"]) == {"torch", "onnxruntime"}
    for c in trained:
        h = saved["command_histograms"][c]
        assert sum(h["pilot"]) == sum(h["prediction"]) == h["ticks"] > 0
    assert len(saved["claims"]) == 4
    times = saved["wall_time_min"]["0"]
    assert {"demonstrations", "evaluation", "processing time", "command histograms"} <= set(times)
    assert {f"loop {c}" for c in trained} <= set(times)
    assert times["total"] == pytest.approx(sum(v for k, v in times.items() if k != "total"), abs=0.1)
    assert times["total"] > 0
    for name in saved["figures"]:
        assert (workdir / name).stat().st_size > 1000, name
    ref = saved["reference"]  # the fly-straight reference flew the same places
    assert ref["intervention_rate"]["n"] == rates["n"]
    assert set(ref["distance_before_failure"]) == set(dist)
    assert "fly-straight reference" in times
    monitor = saved["beyond"]["monitor"]  # judged, or the reason it could not be
    assert "risk monitor" in times and monitor is not None
    assert monitor["scores"] is not None or monitor["errors"]["0"]
    memory = saved["beyond"]["memory"]  # the memory policy's loop, and both loops in rows with gaps
    assert {"memory loop", "gap flights"} <= set(times)
    assert set(memory["arms"]) == {"vae", "vae-memory"} and memory["flights"] == 2  # rows 1 and 6
    assert memory["missing_rate"] == profile.gap_missing_rate
    assert {k: memory["paired"][k]["n"] for k in memory["paired"]} == dict.fromkeys(
        ("alone_distance_m", "watched_failures", "watched_gap_failures"), 2)
    assert memory["seed_differences"]["failures_per_100m"]["n"] == 1  # one seed: nothing to test
    assert memory["seed_differences"]["failures_per_100m"]["ttest"]["p"] is None
    for arm in memory["arms"].values():
        assert arm["alone_distance_m"]["n"] == 2 and 0.0 <= arm["gap_tick_share"]["mean"] <= 1.0
    mission = saved["beyond"]["mission"]  # a row-end detector, and a block of two lanes flown with it
    assert {"row-end detector", "block mission"} <= set(times)
    assert mission["rows_planned"] == [2] and 0 <= mission["rows_completed"][0] <= 2
    assert mission["preset"] == "walnut" and mission["time_min"]["mean"] > 0
    assert (workdir / "seed_0" / "mission" / "mission.png").is_file()
    text = (workdir / REPORT_MD).read_text()
    assert "Student" in text and "Welch" in text and "34.10" in text and "## Run time" in text
    assert "a memory for missing trees" in text and "a whole block" in text
    assert text.count("fly straight (command 0)") >= 2  # a row of the rates, a column of the distances


def test_every_loop_starts_from_the_same_demonstrations(tiny_report) -> None:
    workdir, profile, _ = tiny_report
    here = seed_dir(workdir, 0)
    demos = sorted(p.name for p in (here / DEMOS_DIR / "flights").glob("*.json"))
    assert demos
    for c in (*profile.trained, "vae-memory"):
        for name in demos:
            mine = json.loads((here / c / "iter_0" / "flights" / name).read_text())
            assert mine == json.loads((here / DEMOS_DIR / "flights" / name).read_text())
    from orchardnav.models.registry import load_controller

    memory = load_controller(here / "vae-memory" / f"iter_{profile.loop.iterations}" / "policy")
    assert memory.cfg.policy.history == profile.memory
    assert memory.cfg.policy.history_stride == profile.memory_stride
    # the memory loop reads the VAE loop's encoder: one fit of the same demonstrations
    vae = "iter_0/vae/model.safetensors"
    assert (here / "vae-memory" / vae).read_bytes() == (here / "vae" / vae).read_bytes()
    order = json.loads((here / ORDER_FILE).read_text())["order"]
    assert len(order) == profile.loop.iterations + 1
    assert all(sorted(turn) == sorted(profile.trained) for turn in order)


def test_a_finished_workdir_is_not_flown_again(tiny_report) -> None:
    workdir, profile, doc = tiny_report
    flights = {p: p.stat().st_mtime_ns for p in workdir.rglob("flights/*.json")}
    again = run_reproduce(workdir, profile, seeds=1, workers=1, progress=False)
    assert {p: p.stat().st_mtime_ns for p in workdir.rglob("flights/*.json")} == flights
    assert again["intervention_rate"] == doc["intervention_rate"]


def test_a_seed_finished_before_its_reference_gets_it_on_a_rerun(tiny_report) -> None:
    workdir, profile, doc = tiny_report
    path = seed_dir(workdir, 0) / REFERENCE_FILE
    kept = json.loads(path.read_text())
    path.unlink()
    flights = {p: p.stat().st_mtime_ns for p in workdir.rglob("flights/*.json")}
    again = run_reproduce(workdir, profile, seeds=1, workers=1, progress=False)
    assert json.loads(path.read_text()) == kept  # flown again, the same seed: the same flights
    assert again["reference"] == doc["reference"]
    assert {p: p.stat().st_mtime_ns for p in workdir.rglob("flights/*.json")} == flights


def test_an_older_gap_report_is_written_again_from_its_flights(tiny_report) -> None:
    workdir, profile, doc = tiny_report
    path = seed_dir(workdir, 0) / "gaps" / "gaps.json"
    kept = json.loads(path.read_text())
    old = json.loads(path.read_text())
    for arm in old["arms"].values():
        del arm["watched"]["failures_by_flight"], arm["watched"]["gap_failures_by_flight"]
    path.write_text(json.dumps(old))
    flights = {p: p.stat().st_mtime_ns for p in workdir.rglob("flights/*.json")}
    again = run_reproduce(workdir, profile, seeds=1, workers=1, progress=False)
    assert json.loads(path.read_text()) == kept
    assert again["beyond"]["memory"] == doc["beyond"]["memory"]
    assert {p: p.stat().st_mtime_ns for p in workdir.rglob("flights/*.json")} == flights


def test_another_profile_is_refused(tiny_report) -> None:
    workdir, profile, _ = tiny_report
    other = dataclasses.replace(profile, distance_flights=3)
    with pytest.raises(OrchardNavError, match="another profile"):
        run_reproduce(workdir, other, seeds=1, workers=1, progress=False)


def test_missing_weights_are_refused_before_anything_is_written(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(WEIGHTS_ENV, raising=False)
    with pytest.raises(OrchardNavError, match=PRETRAINED):
        run_reproduce(tmp_path / "w", tiny_reproduce(), workers=1, progress=False)
    with pytest.raises(OrchardNavError, match="nope.h5"):
        run_reproduce(tmp_path / "w", dataclasses.replace(tiny_reproduce(), dronet_weights="nope.h5"))
    assert not (tmp_path / "w").exists()


def test_every_controller_flies_the_same_evaluation_flights(tmp_path) -> None:
    profile = get_reproduce_profile("quick")
    for experiment, part, flying in sections(profile):
        plans = [section_specs(profile, 0, experiment, part, c, tmp_path / c) for c in flying]
        strip = [
            [dataclasses.replace(s, controller="x", controller_name="x") for s in plan] for plan in plans
        ]
        assert all(p == strip[0] for p in strip), (experiment, part)
        assert len({s.seed for s in plans[0]}) == len(plans[0])
    unseen = section_specs(profile, 0, "distance", "unseen_rows", "vae", tmp_path)
    assert len(unseen) == 10 and {s.conditions.row for s in unseen} == {6, 7}
    assert {s.conditions.weather for s in unseen} == {"sunny", "cloudy", "windy"}
    assert {s.conditions.time_of_day for s in unseen} == {"morning", "afternoon"}
    walnut = section_specs(profile, 0, "orchards", "walnut", "vae", tmp_path)
    assert len(walnut) == 6 and {s.conditions.preset for s in walnut} == {"walnut"}
    fast = section_specs(profile, 0, "speeds", "1", "vae", tmp_path)
    slow = section_specs(profile, 0, "speeds", "0.6", "vae", tmp_path)
    assert [s.conditions.replace(speed=0.6) for s in fast] == [s.conditions for s in slow]
    assert all("dronet-pretrained" not in c for e, _, c in sections(profile) if e != "distance")


def test_the_quick_reproduction_is_the_quick_loop_with_its_two_network_fits_cut() -> None:
    loop = get_reproduce_profile("quick").loop
    quick = get_profile("quick")
    assert loop.vae.trainer.epochs == REPRODUCE_QUICK_VAE_EPOCHS < quick.vae.trainer.epochs
    assert loop.dronet.trainer.epochs == REPRODUCE_QUICK_DRONET_EPOCHS < quick.dronet.trainer.epochs
    assert (loop.rollout_flights_per_row, loop.eval_flights, loop.eval_flights_per_row) == (3, 0, 0)
    same = {k: getattr(quick, k) for k in ("vae", "dronet", "rollout_flights_per_row", "eval_flights",
                                           "eval_flights_per_row")}
    assert dataclasses.replace(loop, **same) == quick


def test_the_standard_reproduction_has_the_papers_vae_and_rows() -> None:
    standard, paper = get_reproduce_profile("standard"), get_profile("paper")
    assert standard.loop.vae.model == paper.vae.model and standard.loop.vae.beta == 3.0
    assert standard.loop.vae.model.image_size == 128 and standard.loop.vae.model.latent_dim == 256
    assert standard.loop.conditions.row_length == paper.conditions.row_length
    assert standard.loop.dronet.frame_size == 128 and standard.orchard_row_length is None
    flights = (standard.distance_flights, standard.orchard_flights_per_row, standard.speed_flights_per_row)
    assert flights == (4, 1, 1)  # one run: ≈ 2.1 h on a 2-core CPU (docs/reproduce.md)


@pytest.mark.parametrize(
    "bad",
    [
        {"controllers": ("ross2013", "dronet")},
        {"controllers": ("vae", "apple")},
        {"unseen_rows": (1,)},
        {"training_rows": (7,)},
        {"distance_flights": 0},
        {"speeds": (5.0,)},
    ],
)
def test_bad_profiles_are_refused(bad) -> None:
    with pytest.raises(OrchardNavError):
        get_reproduce_profile("tiny", **bad)


def _doc(vae: list[float], base: list[float], p: float, far: str) -> dict:
    from orchardnav.eval.metrics import sample_summary

    rates = {
        c: {"1": sample_summary(v), "2": sample_summary(v)}
        for c, v in (("vae", vae), ("ross2013", base), ("dronet", base))
    }
    tt = {b: {"2": {"t": 3.0, "p": p}} for b in ("ross2013", "dronet")}
    dist = {
        "unseen_rows": {c: sample_summary([9.0 if c == far else 3.0]) for c in ("vae", "ross2013", "dronet")}
    }
    speeds = {
        c: {s: sample_summary([9.0 if c == far else 3.0]) for s in ("0.8", "1")}
        for c in ("vae", "ross2013", "dronet")
    }
    return {
        "intervention_rate": rates,
        "ttests": tt,
        "distance_before_failure": dist,
        "speeds": speeds,
        "controllers": ["vae", "ross2013", "dronet"],
    }


def test_a_latency_file_of_the_torch_path_alone_is_read_as_that_backend() -> None:
    from orchardnav.report.document import processing_time

    entry = {"mean_ms": 3.0, "std_ms": 0.2, "median_ms": 2.9, "p99_ms": 4.0, "backend": "torch", "threads": 1}
    got = processing_time([{"threads_1": entry, "threads_2": {**entry, "threads": 2}}])
    assert got["backend"] == "torch" and got["median"] == 2.9 and set(got["by_backend"]) == {"torch"}


def test_the_processing_time_is_the_least_disturbed_seeds() -> None:
    from orchardnav.report.document import processing_time

    def seed(onnx_ms: float) -> dict:
        one = {"mean_ms": onnx_ms, "std_ms": 0.1, "median_ms": onnx_ms, "p99_ms": onnx_ms + 1, "threads": 1}
        return {"onnxruntime": {"threads_1": {**one, "backend": "onnxruntime"}},
                "torch": {"threads_1": {**one, "median_ms": 9.0, "backend": "torch"}}}

    got = processing_time([seed(2.8), seed(0.9), seed(3.2)])  # a busy machine only adds time
    assert got["backend"] == "onnxruntime" and got["median"] == 0.9
    assert got["by_backend"]["torch"]["threads_1"]["median_ms"] == 9.0


def test_claims_follow_the_numbers() -> None:
    good = [c["reproduced"] for c in claims(_doc([0.05, 0.07], [0.3, 0.4], 0.01, "vae"))]
    assert good == [True, True, True, True]
    bad = [c["reproduced"] for c in claims(_doc([0.2, 0.3], [0.1, 0.15], 0.5, "dronet"))]
    assert bad == [False, False, False, False]
    not_significant = claims(_doc([0.05, 0.07], [0.3, 0.4], 0.2, "vae"))[1]["reproduced"]
    assert not_significant is False


def test_the_command_reports_a_finished_workdir(tiny_report, capsys) -> None:
    from orchardnav.cli.main import run

    workdir, profile, _ = tiny_report
    args = [
        "reproduce",
        "--workdir",
        str(workdir),
        "--profile",
        "tiny",
        "--controllers",
        ",".join(profile.controllers),
        "--workers",
        "1",
        "--no-progress",
    ]
    if profile.dronet_weights:
        args += ["--dronet-weights", profile.dronet_weights]
    assert run(args) == 0
    out = capsys.readouterr().out
    assert "intervention rate, VAE controller" in out and "report.md" in out


def test_a_vae_is_shared_only_from_a_finished_iteration(tmp_path) -> None:
    from orchardnav.report.run import share_vae

    src, dst = tmp_path / "vae", tmp_path / "memory"
    (src / "iter_0" / "vae").mkdir(parents=True)
    (src / "iter_0" / "vae" / "model.safetensors").write_bytes(b"weights")
    with pytest.raises(OrchardNavError, match="no fitted iteration-0 VAE"):
        share_vae(src, dst)
    assert not dst.exists()
    (src / "iter_0" / "fit.json").write_text("{}")
    (src / "iter_0" / "vae" / ".writer.lock").write_text("1")
    cut = dst / "iter_0" / "vae"
    cut.mkdir(parents=True)
    (cut / "config.yaml").write_text("a fit cut before its first checkpoint")
    share_vae(src, dst)
    assert sorted(p.name for p in cut.iterdir()) == ["model.safetensors"]
    (cut / "model.safetensors").write_bytes(b"its own")
    share_vae(src, dst)  # a VAE already there is left alone
    assert (cut / "model.safetensors").read_bytes() == b"its own"


def test_an_interrupted_step_keeps_its_time_and_a_resumed_one_adds_up(tmp_path) -> None:
    with pytest.raises(KeyboardInterrupt), timed(tmp_path, "memory loop"):
        time.sleep(0.3)
        raise KeyboardInterrupt
    first = json.loads((tmp_path / TIMINGS_FILE).read_text())["memory loop"]
    with timed(tmp_path, "memory loop"):
        time.sleep(0.3)
    assert first >= 0.3 and json.loads((tmp_path / TIMINGS_FILE).read_text())["memory loop"] >= first + 0.2
