"""Every command of the README's CLI table on tiny settings: it exits 0 and writes what it says.

(`world`, `data` and `train` have their own CLI tests beside their packages.)
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from orchardnav.cli.main import app

pytestmark = pytest.mark.filterwarnings("ignore:no validation set")
runner = CliRunner()
TINY_FLIGHT = ["--row-length", "6", "--image-width", "32", "--image-height", "32", "--max-time-s", "12"]


def invoke(*args: str) -> str:
    res = runner.invoke(app, list(args), env={"COLUMNS": "250"})
    assert res.exit_code == 0, res.output
    return res.output


@pytest.fixture(scope="module")
def tiny_workdir(tmp_path_factory) -> Path:
    workdir = tmp_path_factory.mktemp("cli") / "w"
    out = invoke("dagger", "--workdir", str(workdir), "--profile", "tiny", "--workers", "1", "--no-progress")
    assert "interv. rate" in out and (workdir / "summary.json").is_file()
    return workdir


def test_dagger_tiny_writes_a_finished_workdir(tiny_workdir) -> None:
    summary = json.loads((tiny_workdir / "summary.json").read_text())
    assert [r["iteration"] for r in summary["iterations"]] == [0, 1]
    assert (tiny_workdir / "iter_1" / "policy" / "model.safetensors").is_file()
    assert (tiny_workdir / "intervention_rate.png").is_file()


def test_dagger_flags_come_from_the_profile(tmp_path) -> None:
    out = invoke("dagger", "--help")
    for flag in ("--iterations", "--seed", "--controller", "--speed", "--height", "--row-length",
                 "--rollout-flights-per-row"):
        assert flag in out, flag
    res = _cli("dagger", "--workdir", str(tmp_path / "w"), "--profile", "tiny", "--controller", "nope")
    assert res.returncode == 2 and "controller must be one of" in res.stderr, res.stderr
    assert not (tmp_path / "w").exists()


@pytest.mark.parametrize("where", [["--rows", "6"],
                                   ["--preset", "walnut", "--runtime", "torch", "--rows", "1"]])
def test_eval_fly_unseen_rows_and_the_walnut_orchard(tiny_workdir, tmp_path, where) -> None:
    out_dir = tmp_path / "eval"
    out = invoke("eval", "fly", "--controller", str(tiny_workdir / "iter_1" / "policy"), "--out",
                 str(out_dir), *where, "--workers", "1", *TINY_FLIGHT)
    assert "intervention_rate" in out
    doc = json.loads((out_dir / "metrics.json").read_text())
    assert doc["conditions"]["preset"] == ("walnut" if "walnut" in where else "mixed")
    assert [f["row"] for f in doc["flights"]] == [int(where[-1])]
    assert [f["runtime"] for f in doc["flights"]] == ["torch" if "torch" in where else "onnxruntime"]
    assert len(list((out_dir / "maps").glob("*.png"))) == 1


def test_eval_plots_and_ttest(tiny_workdir, tmp_path) -> None:
    (tiny_workdir / "intervention_rate.png").unlink()
    out = invoke("eval", "plots", str(tiny_workdir))
    assert "intervention_rate.png" in out and (tiny_workdir / "intervention_rate.png").is_file()
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"rollouts": {"intervention_rates": [0.30, 0.40, 0.35, 0.32]}}))
    b.write_text(json.dumps({"rollouts": {"intervention_rates": [0.05, 0.10, 0.08, 0.06]}}))
    res = json.loads(invoke("eval", "ttest", str(a), str(b)).strip().splitlines()[-1])
    assert res["p"] < 0.01


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchardnav.cli.main", *args], capture_output=True,
                          text=True, timeout=120)


def test_eval_ttest_bad_files_are_one_line(tiny_workdir, tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    demo = tiny_workdir / "iter_0" / "metrics.json"  # pilot flights only: no rollouts
    for a in (tmp_path / "missing.json", bad, demo):
        res = _cli("eval", "ttest", str(a), str(tiny_workdir / "iter_1" / "metrics.json"))
        assert res.returncode == 2, res.stderr
        assert res.stderr.strip().count("\n") == 0 and str(a) in res.stderr


def test_eval_seeds_runs_the_loop_per_seed_and_tables_them(tmp_path) -> None:
    out = invoke("eval", "seeds", "--workdir", str(tmp_path / "s"), "--seeds", "0,1", "--profile", "tiny",
                 "--workers", "1", "--no-progress")
    assert "mean ± sd" in out and "rate iter_1" in out
    doc = json.loads((tmp_path / "s" / "seeds.json").read_text())
    assert doc["seeds"] == [0, 1] and set(doc["per_seed"]) == {"0", "1"}
    from orchardnav.config import load_yaml
    from orchardnav.imitation import DaggerProfile

    assert load_yaml(DaggerProfile, tmp_path / "s" / "seed_1" / "profile.yaml").seed == 1
    bad = runner.invoke(app, ["eval", "seeds", "--workdir", str(tmp_path / "b"), "--seeds", "a,b"])
    assert bad.exit_code != 0 and "--seeds" in str(bad.exception or bad.output)


def test_sim_expert_flies_a_short_row(tmp_path) -> None:
    out = invoke("sim", "expert", "--out", str(tmp_path), "--presets", "walnut", "--row", "1",
                 "--frames", "2", "--weather", "windy", *TINY_FLIGHT)
    assert "walnut" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["row"] == 1 and summary["conditions"]["weather"] == "windy"
    assert "preset" not in summary["conditions"] and list(summary["flights"]) == ["walnut"]
    assert (tmp_path / "walnut_frames.png").is_file() and (tmp_path / "walnut_map.png").is_file()


def test_demo_runs_the_quick_profile(monkeypatch, tmp_path) -> None:
    import orchardnav.imitation.loop as loop

    seen = {}

    def fake(workdir, profile, workers=None, progress=True):
        seen.update(workdir=workdir, profile=profile.name)
        return {"iterations": []}

    monkeypatch.setattr(loop, "run_dagger", fake)
    out = invoke("demo", "--workdir", str(tmp_path / "d"))
    assert seen == {"workdir": tmp_path / "d", "profile": "quick"}
    assert "orchardnav reproduce --workdir runs/reproduce --profile quick" in out


def test_bench_sim_and_data_print_one_json_line(tmp_path) -> None:
    sim = json.loads(invoke("bench", "sim", "--json", "--ticks", "5", "--ticks-large", "2"))
    assert sim["frames_per_s"] > 0 and sim["gl_backend"]
    data = json.loads(invoke("bench", "data", "--json", "--record-ticks", "5", "--loader-samples", "32",
                             "--batch-size", "8", "--size", "32"))
    assert data["recorder_ticks_per_s"] > 0 and data["loader_samples_per_s"] > 0


def test_bench_rollout_prints_the_flights_throughput() -> None:
    res = json.loads(invoke("bench", "rollout", "--json", "--workers", "1", "--flights", "1"))
    assert res["backend"] == "local" and res["workers"] == 1 and res["flights"] == 1
    assert res["ticks"] > 0 and res["ticks_per_s"] > 0 and res["flights_per_s"] > 0
    assert res["image_hw"] == [32, 32]


def test_bench_rollout_with_a_controller_on_each_runtime(tiny_workdir, tmp_path) -> None:
    policy = tmp_path / "policy"
    shutil.copytree(tiny_workdir / "iter_1" / "policy", policy)
    for runtime in ("torch", "onnxruntime"):
        res = json.loads(invoke("bench", "rollout", "--json", "--workers", "1", "--flights", "1",
                                "--controller", str(policy), "--runtime", runtime, "--no-record"))
        assert res["runtime"] == runtime and res["controller"] == str(policy.resolve())
        assert res["ticks_per_s"] > 0
    assert not list(policy.glob("*.onnx"))  # an input: its graph went into the flights' folder
    bad = runner.invoke(app, ["bench", "rollout", "--controller", str(policy), "--runtime", "tensorrt"])
    assert bad.exit_code != 0 and "runtime must be one of" in str(bad.exception or bad.output)


def test_export_fp32_and_int8_with_its_closed_loop_check(tiny_workdir, tmp_path) -> None:
    out = tmp_path / "policy.onnx"
    text = invoke("export", str(tiny_workdir / "iter_1" / "policy"), str(out), "--frame-size", "32x32",
                  "--int8", "--calibration", str(tiny_workdir / "dataset"), "--check-flights", "1",
                  "--check-row-length", "6", "--workers", "1")
    report = json.loads(out.with_suffix(".json").read_text())
    assert out.is_file() and (tmp_path / "policy-int8.onnx").is_file() and "closed loop" in text
    assert report["fp32"]["check"]["max_abs_diff"] <= 1e-4 and report["fp32"]["check"]["frames"] == 64
    loop = report["int8"]["closed_loop"]
    assert loop["flights"] == 1 and loop["fp32"]["mean_m"] >= 0 and isinstance(loop["passed"], bool)
    assert report["int8"]["command_error"]["frames"] == 64


def test_bench_latency_times_every_backend(tiny_workdir) -> None:
    run = tiny_workdir / "iter_1" / "policy"
    res = json.loads(invoke("bench", "latency", "--json", "--run", f"vae={run}", "--iterations", "3",
                            "--warmup", "1", "--frame-size", "48x64"))
    vae = res["controllers"]["vae"]
    assert set(vae) == {"torch", "onnxruntime", "onnxruntime_int8"}
    for backend, by_threads in vae.items():
        assert set(by_threads) == {"threads_1", "threads_2"}
        assert all(e["median_ms"] > 0 and e["backend"] == backend for e in by_threads.values())
    assert res["orderings"]["best_median_ms"]["vae"] > 0 and res["frame_hw"] == [48, 64]
    assert set(res["monitor"]) == {"threads_1", "threads_2"}  # the paper-sized risk monitor
    assert res["orderings"]["monitor_median_ms"] > 0


def test_every_command_has_help() -> None:
    for args in (["world", "make"], ["world", "map"], ["sim", "expert"], ["eval", "fly"], ["eval", "plots"],
                 ["eval", "seeds"], ["eval", "ttest"], ["dagger"], ["demo"], ["reproduce"], ["bench", "sim"],
                 ["bench", "data"], ["bench", "train"], ["bench", "latency"], ["bench", "rollout"],
                 ["bench", "memory"], ["bench", "estimate"],
                 ["export"], ["fly"], ["sim", "serve"], ["sim", "fly"], ["monitor", "fit"],
                 ["monitor", "assist"], ["eval", "gaps"], ["mission", "row-end"], ["mission", "fly"],
                 ["signing", "make"], ["signing", "show"]):
        assert "Usage" in invoke(*args, "--help"), args


def test_dagger_paper_policy_flag_fits_one_mlp(tmp_path) -> None:
    from orchardnav.config import load_yaml
    from orchardnav.imitation import DaggerProfile

    invoke("dagger", "--workdir", str(tmp_path / "w"), "--profile", "tiny", "--paper-policy",
           "--iterations", "0", "--workers", "1", "--no-progress")
    saved = load_yaml(DaggerProfile, tmp_path / "w" / "profile.yaml")
    assert saved.policy.model.ensemble == 1 and saved.policy.trainer.patience == 5


def test_dagger_memory_flag_trains_and_flies_a_memory_policy(tmp_path) -> None:
    from orchardnav.config import load_yaml
    from orchardnav.imitation import DaggerProfile
    from orchardnav.models.registry import load_controller

    invoke("dagger", "--workdir", str(tmp_path / "w"), "--profile", "tiny", "--memory", "3",
           "--memory-stride", "4", "--workers", "1", "--no-progress")
    saved = load_yaml(DaggerProfile, tmp_path / "w" / "profile.yaml")
    assert (saved.policy.model.history, saved.policy.model.history_stride) == (3, 4)
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert summary["iterations"][1]["flights"] == 1  # flown under the pilot's watch
    assert load_controller(tmp_path / "w" / "iter_1" / "policy").has_memory
    res = _cli("dagger", "--workdir", str(tmp_path / "d"), "--profile", "tiny", "--memory", "3",
               "--controller", "dronet")
    assert res.returncode == 2 and "--memory is the VAE policy's" in res.stderr, res.stderr
    assert not (tmp_path / "d").exists()


def test_eval_gaps_flies_each_controller_on_the_same_gap_flights(tiny_workdir, tmp_path) -> None:
    run = str(tiny_workdir / "iter_1" / "policy")
    out = invoke("eval", "gaps", "--controllers", f"a={run},b={run}", "--out", str(tmp_path / "g"),
                 "--rows", "6", "--flights", "1", "--row-length", "6", "--image-size", "32", "--workers", "1",
                 "--no-progress")
    assert "before a failure" in out and "b: less a, flight by flight: alone m +0.00 (p -)" in out
    doc = json.loads((tmp_path / "g" / "gaps.json").read_text())
    assert doc["missing_rate"] == 0.25 and set(doc["arms"]) == {"a", "b"}
    assert doc["arms"]["a"] == doc["arms"]["b"]  # the same controller on the same flights
    assert all(d["values"] == [0.0] and d["ttest"]["p"] is None for d in doc["paired"]["b"].values())
    res = _cli("eval", "gaps", "--controllers", f"a={run},a={run}", "--out", str(tmp_path / "h"))
    assert res.returncode == 2 and "distinct NAME=RUN_FOLDER" in res.stderr, res.stderr


def test_the_walnut_takeover_script_flies_both_pilots_on_the_same_lanes(tiny_workdir, tmp_path) -> None:
    script = Path(__file__).parents[2] / "scripts" / "walnut_takeover.py"
    res = subprocess.run([sys.executable, str(script), "--loop", str(tiny_workdir), "--out", str(tmp_path),
                          "--rows", "1", "--flights", "1", "--row-length", "6", "--workers", "1"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert set(doc) == {"default", "fast"}
    assert doc["fast"]["reaction_delay_s"][0] < doc["default"]["reaction_delay_s"][0]
    for arm in doc.values():
        assert arm["flights"] == 1 and arm["collisions"] == len(arm["collided"])
        assert all(isinstance(c["pilot_flying"], bool) and c["pilot_for_s"] >= 0 for c in arm["collided"])
    assert (tmp_path / "fast" / "flights" / "r1-0.json").is_file()


def test_dagger_and_reproduce_take_a_pilot_variant(tmp_path) -> None:
    from orchardnav.config import load_yaml
    from orchardnav.imitation import DaggerProfile

    invoke("dagger", "--workdir", str(tmp_path / "w"), "--profile", "tiny", "--pilot", "late",
           "--iterations", "0", "--workers", "1", "--no-progress")
    saved = load_yaml(DaggerProfile, tmp_path / "w" / "profile.yaml")
    assert tuple(saved.pilot.intervention.reaction_delay) == (0.9, 0.25)
    res = runner.invoke(app, ["reproduce", "--workdir", str(tmp_path / "r"), "--profile", "tiny",
                              "--pilot", "sleepy"])
    assert res.exit_code != 0 and "unknown pilot 'sleepy'" in str(res.exception)
    assert not (tmp_path / "r").exists()


def test_dagger_camera_flag_sets_camera_vae_and_beta(tmp_path) -> None:
    from orchardnav.config import load_yaml
    from orchardnav.imitation import DaggerProfile, tiny_profile

    invoke("dagger", "--workdir", str(tmp_path / "w"), "--profile", "tiny", "--camera", "64",
           "--iterations", "0", "--workers", "1", "--no-progress")
    saved = load_yaml(DaggerProfile, tmp_path / "w" / "profile.yaml")
    assert (saved.sim.image_width, saved.sim.image_height, saved.vae.model.image_size) == (64, 64, 64)
    assert saved.vae.beta == tiny_profile().vae.beta * 4  # per pixel as heavy as at 32 px


def test_dagger_schedule_replay_and_label_flags_set_the_flight_plan(tmp_path) -> None:
    from orchardnav.config import load_yaml
    from orchardnav.imitation import DaggerProfile

    invoke("dagger", "--workdir", str(tmp_path / "w"), "--profile", "tiny", "--schedule", "all",
           "--replay-flights", "--label-vae-flights", "--iterations", "0", "--workers", "1", "--no-progress")
    saved = load_yaml(DaggerProfile, tmp_path / "w" / "profile.yaml")
    assert saved.replay_flights and (saved.demo_seasons, saved.iteration_seasons) == ((), ())
    assert saved.label_vae_flights
    # The tiny profile flies summer only: the paper's schedule names seasons it has not.
    res = _cli("dagger", "--workdir", str(tmp_path / "p"), "--profile", "tiny", "--schedule", "paper")
    assert res.returncode == 2 and "--schedule paper: demo_seasons must be among" in res.stderr, res.stderr
    res = _cli("dagger", "--workdir", str(tmp_path / "p"), "--profile", "tiny", "--schedule", "spring")
    assert res.returncode == 2 and "one of paper, all" in res.stderr, res.stderr
    assert not (tmp_path / "p").exists()
