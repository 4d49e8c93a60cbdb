"""`orchardnav train …` and `orchardnav bench train`: thin wrappers, flags from the configs."""

from __future__ import annotations

import json

import torch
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
                              "8", "--policy-steps", "2"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output.strip().splitlines()[-1])
    assert out["vae_images_per_s"] > 0 and out["policy_latents_samples_per_s"] > 0
    assert out["device"] == "cpu"
