"""`orchardnav train …` and `orchardnav bench train`: thin wrappers, flags from the configs."""

from __future__ import annotations

import json

import pytest
import torch
from train_helpers import record, tiny_vae_cfg
from typer.testing import CliRunner

from orchardnav.cli.flags import flags_of
from orchardnav.cli.main import app
from orchardnav.cli.train import style_of
from orchardnav.models.checkpoint import read_run_config
from orchardnav.train.policy import PolicyTrainConfig
from orchardnav.train.vae import VAETrainConfig

torch.set_num_threads(1)
runner = CliRunner()

TINY = ["--image-size", "32", "--latent-dim", "8", "--epochs", "1", "--batch-size", "8",
        "--device", "cpu", "--no-progress", "--max-steps-per-epoch", "2", "--lr", "1e-3"]


def test_every_scalar_field_is_a_flag_with_help():
    flags = {f.param: f for f in flags_of(VAETrainConfig, style_of(VAETrainConfig))}
    assert {"epochs", "batch_size", "lr", "image_size", "beta", "augment_flip_p"} <= set(flags)
    assert all(f.help for f in flags.values())
    pflags = {f.param for f in flags_of(PolicyTrainConfig, style_of(PolicyTrainConfig))}
    assert "latent_dim" not in pflags and "sample_latent" in pflags


def test_train_vae_then_policy_then_resume(tiny_dataset, tmp_path, monkeypatch):
    vae = tmp_path / "vae"
    res = runner.invoke(app, ["train", "vae", "--data", str(tiny_dataset), "--out", str(vae),
                              *TINY, "--beta", "2.5"])
    assert res.exit_code == 0, res.output
    cfg = read_run_config(vae, "vae")
    assert cfg.train["beta"] == 2.5 and cfg.model_config["image_size"] == 32
    pol = tmp_path / "pol"
    args = ["train", "policy", "--vae", str(vae), "--data", str(tiny_dataset), "--out", str(pol),
            "--max-iteration", "1", "--epochs", "1", "--device", "cpu", "--no-progress",
            "--batch-size", "8"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    # --resume with no flags continues with the saved config (here: already finished)
    res = runner.invoke(app, ["train", "vae", "--data", str(tiny_dataset), "--out", str(vae),
                              "--resume", "--no-progress"])
    assert res.exit_code == 0, res.output


def test_bad_input_is_one_line_exit_2(tiny_dataset, tmp_path):
    import subprocess
    import sys

    from orchardnav.cli.main import main

    res = subprocess.run(
        [sys.executable, "-c", "from orchardnav.cli.main import main; main()", "train", "vae",
         "--data", str(tiny_dataset), "--out", str(tmp_path / "x"), "--batch-size", "-4"],
        capture_output=True, text=True,
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("orchardnav: error:")
    assert "-4" in res.stderr
    assert main  # imported for the entry point's existence


def test_bench_train_json_small():
    res = runner.invoke(app, ["bench", "train", "--json", "--device", "cpu", "--image-size",
                              "32", "--vae-batch", "2", "--vae-steps", "1", "--policy-batch",
                              "8", "--policy-steps", "2", "--loader-frames", "20", "--loader-images", "8"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output.strip().splitlines()[-1])
    assert out["vae_images_per_s"] > 0 and out["policy_latents_samples_per_s"] > 0
    assert out["vae_images_per_s_fp32"] > 0 and out["vae_speedup"] > 0
    assert out["vae_encode_images_per_s"] > 0 and out["loader_images_per_s"] > 0
    assert out["loader_workers"] == 0 and out["loader_share_of_step"] > 0  # a CPU loads in-process
    assert out["peak_rss_mib"] > 0
    assert out["device"] == "cpu"


def test_bench_memory_and_estimate(tmp_path):
    res = runner.invoke(app, ["bench", "memory", "--json", "--frames", "40,80", "--image-size", "32",
                              "--batch-size", "16"])
    assert res.exit_code == 0, res.output
    mem = json.loads(res.output.strip().splitlines()[-1])
    small, large = mem["sizes"]["40"], mem["sizes"]["80"]
    assert large["cache_mib"] == pytest.approx(2 * small["cache_mib"], rel=0.05)
    assert small["anon_mib_peak"] >= small["anon_mib_before"] > 0
    train = tmp_path / "train.json"
    timed = {"vae_images_per_s": 100, "vae_encode_images_per_s": 400, "policy_latents_samples_per_s": 5000,
             "image_size": 96, "vae_channels": [16, 32, 64, 128, 128]}  # the quick profile's VAE
    train.write_text(json.dumps(timed) + "\n")
    rollout = tmp_path / "rollout.json"
    rollout.write_text("some log line\n" + json.dumps({"ticks_per_s": 120}) + "\n")
    res = runner.invoke(app, ["bench", "estimate", "--json", "--profile", "quick", "--train", str(train),
                              "--rollout", str(rollout)])
    assert res.exit_code == 0, res.output
    est = json.loads(res.output.strip().splitlines()[-1])
    assert est["profile"] == "quick" and est["total_minutes"] > est["minutes"]["vae_fit"] > 0
    res = runner.invoke(app, ["bench", "estimate", "--profile", "paper", "--train", str(train),
                              "--rollout", str(rollout)])
    assert res.exit_code != 0 and "bench train --profile paper" in str(res.exception)
    res = runner.invoke(app, ["bench", "estimate", "--train", str(tmp_path / "none.json"),
                              "--rollout", str(rollout)])
    assert res.exit_code != 0 and "--train" in str(res.exception)


def _vae_args(data, out, *extra):
    return ["train", "vae", "--data", str(data), "--out", str(out), *TINY, *extra]


def test_a_start_that_fails_before_its_first_checkpoint_leaves_nothing(tiny_dataset, tmp_path,
                                                                        monkeypatch):
    import pytest

    from orchardnav.train import vae as vae_module

    def boom(self, resume=False):
        raise RuntimeError("killed before the first epoch ended")

    monkeypatch.setattr(vae_module.Trainer, "fit", boom)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="killed"):
        vae_module.train_vae(tiny_dataset, out, tiny_vae_cfg(epochs=1))
    assert not out.exists()  # this call made it: all gone
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(RuntimeError, match="killed"):
        vae_module.train_vae(tiny_dataset, mine, tiny_vae_cfg(epochs=1))
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]  # only what the call wrote goes
    monkeypatch.undo()
    # neither a fresh start nor --resume is then refused over a leftover folder
    res = runner.invoke(app, _vae_args(tiny_dataset, mine))
    assert res.exit_code == 0, res.output
    assert (mine / "notes.txt").read_text() == "keep"


def test_the_run_folder_is_locked_while_it_trains(tiny_dataset, tmp_path, monkeypatch):
    import os

    import pytest

    from orchardnav.errors import OrchardNavError
    from orchardnav.lock import FolderLock, holder
    from orchardnav.train import vae as vae_module

    seen = []
    fit = vae_module.Trainer.fit

    def spy(self, resume=False):
        seen.append(holder(self.out_dir))
        return fit(self, resume=resume)

    monkeypatch.setattr(vae_module.Trainer, "fit", spy)
    out = tmp_path / "run"
    vae_module.train_vae(tiny_dataset, out, tiny_vae_cfg(epochs=1))
    assert seen == [os.getpid()] and holder(out) is None  # held while training, then given up
    busy = tmp_path / "busy"
    busy.mkdir()
    with FolderLock(busy, "run"):  # another writer holds it
        before = sorted(p.name for p in busy.iterdir())
        with pytest.raises(OrchardNavError, match="being written by process"):
            vae_module.train_vae(tiny_dataset, busy, tiny_vae_cfg(epochs=1))
        assert sorted(p.name for p in busy.iterdir()) == before


def test_a_hold_out_that_takes_every_demonstration_says_what_to_do(tmp_path, caplog):
    import numpy as np
    import pytest

    from orchardnav.data.reader import FlightDataset
    from orchardnav.errors import OrchardNavError
    from orchardnav.train.common import split

    record(tmp_path / "ds", episodes=2)  # episode e is of iteration e
    ds = FlightDataset(tmp_path / "ds")
    held_out = {int(np.random.default_rng(s).permutation(2)[0]): s for s in range(20)}
    # only episode 0 has demonstrations of iteration 0, and the hold-out takes it
    with pytest.raises(OrchardNavError, match="takes all 12 pilot demonstrations.*--val-fraction 0"):
        split(ds, 0.1, held_out[0], controlled_by="pilot", max_iteration=0)
    # the hold-out takes episode 1, with none of them: a warning, and the fit goes on
    train, val = split(ds, 0.1, held_out[1], controlled_by="pilot", max_iteration=0)
    assert (train, val) == ([0], [1]) and "--val-fraction 0" in caplog.text
    assert split(ds, 0.0, 0, controlled_by="pilot", max_iteration=0) == ([0, 1], [])
    with pytest.raises(OrchardNavError, match="no episodes to train on"):
        split(ds, 0.1, 0, episodes=[])
    with pytest.raises(OrchardNavError, match="no agent demonstrations"):
        split(ds, 0.1, 0, episodes=[0], controlled_by="agent", max_iteration=-1)
