"""Data-parallel training under torchrun: sharding, the environment, and real 2-rank gloo runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
import torch
from torch import nn
from torch.utils.data import TensorDataset
from train_helpers import TINY_VAE, tiny_vae_cfg

from orchardnav.cli.main import run
from orchardnav.config import save_yaml
from orchardnav.data.reader import FlightDataset
from orchardnav.data.torch import ImageFrames
from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import RESUME_FILE, read_weights
from orchardnav.models.registry import load_model
from orchardnav.models.vae import VAE, to_model_range
from orchardnav.train.distributed import (
    DistEnv,
    Distributed,
    env_of,
    rank_seed,
    resolve_backend,
    session,
    shard_indices,
)
from orchardnav.train.trainer import Trainer, TrainerConfig, TrainTask, _EpochSampler

torch.set_num_threads(1)

TORCHRUN_ENV = ("WORLD_SIZE", "RANK", "LOCAL_RANK", "LOCAL_WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT",
                "GROUP_RANK", "ROLE_RANK", "TORCHELASTIC_RUN_ID")


def _torchrun(args: list[str], cwd, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m torch.distributed.run --standalone --nproc-per-node 2 …`` (a free port of its own)."""
    env = {k: v for k, v in os.environ.items() if k not in TORCHRUN_ENV}
    env["OMP_NUM_THREADS"] = "1"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           *args]
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
    return res


# --- sharding --------------------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 1, 7, 8, 13, 64])
@pytest.mark.parametrize("world", [1, 2, 3, 4])
def test_shards_are_disjoint_equal_and_cover_all_but_the_remainder(n, world):
    shards = [shard_indices(n, 5, 2, world, r) for r in range(world)]
    assert all(len(s) == n // world for s in shards)  # every rank runs the same steps
    every = torch.cat(shards).tolist()
    assert len(set(every)) == len(every)  # disjoint
    assert set(every) <= set(range(n)) and len(every) == n - n % world  # < one per rank left out
    # the first k of every shard are together the permutation's first k·world entries
    perm = shard_indices(n, 5, 2)
    for k in range(n // world + 1):
        assert sorted(torch.cat([s[:k] for s in shards]).tolist()) == sorted(perm[: k * world].tolist())


def test_shards_are_deterministic_per_seed_and_epoch():
    a = shard_indices(50, 3, 1, 2, 1)
    assert torch.equal(a, shard_indices(50, 3, 1, 2, 1))
    assert not torch.equal(a, shard_indices(50, 3, 2, 2, 1))  # another epoch, another order
    assert not torch.equal(a, shard_indices(50, 4, 1, 2, 1))  # another seed too
    # the samples left out of an epoch change with it
    left_out = {e: set(range(51)) - set(torch.cat([shard_indices(51, 0, e, 4, r) for r in range(4)])
                                           .tolist()) for e in range(6)}
    assert len({frozenset(v) for v in left_out.values()}) > 1


def test_one_rank_is_the_single_process_permutation():
    # the order single-process training has always drawn: unchanged, bit for bit
    g = torch.Generator().manual_seed(7 * 1_000_003 + 3)
    assert torch.equal(shard_indices(37, 7, 3), torch.randperm(37, generator=g))
    sampler = _EpochSampler(37, 7, 3, start=8)
    assert list(sampler) == shard_indices(37, 7, 3)[8:].tolist() and len(sampler) == 29
    ranked = _EpochSampler(37, 7, 3, start=8, world_size=2, rank=1)
    assert list(ranked) == shard_indices(37, 7, 3, 2, 1)[8:].tolist() and len(ranked) == 10
    assert rank_seed(7, 0) == 7 and rank_seed(7, 1) != 7


def test_bad_ranks_are_refused():
    with pytest.raises(ValueError, match="rank"):
        shard_indices(10, 0, 0, 2, 2)
    with pytest.raises(ValueError, match="world_size"):
        shard_indices(10, 0, 0, 0, 0)


# --- the environment -------------------------------------------------------------------


def test_environment_without_torchrun_is_one_process():
    assert env_of({}) == DistEnv() and not env_of({}).distributed
    with pytest.warns(UserWarning, match="WORLD_SIZE is not"):
        assert env_of({"RANK": "3"}) == DistEnv()  # a stray RANK: still one process
    one = env_of({"WORLD_SIZE": "1", "RANK": "0", "LOCAL_RANK": "0"})
    assert not one.distributed and one.is_main  # torchrun with one rank: no process group
    two = env_of({"WORLD_SIZE": "2", "RANK": "1", "LOCAL_RANK": "1"})
    assert two.distributed and not two.is_main and two.local_rank == 1
    with session("cpu", "auto", environ={"WORLD_SIZE": "1", "RANK": "0", "LOCAL_RANK": "0"}) as d:
        assert not d.distributed and not torch.distributed.is_initialized()
        assert d.main_only(lambda: 3) == 3 and d.all_gather_object(4) == [4]


@pytest.mark.parametrize(("environ", "match"), [
    ({"WORLD_SIZE": "2"}, r"\$RANK and \$LOCAL_RANK are not"),
    ({"WORLD_SIZE": "2", "RANK": "0"}, r"\$LOCAL_RANK is not"),
    ({"WORLD_SIZE": "two", "RANK": "0", "LOCAL_RANK": "0"}, "'two'"),
    ({"WORLD_SIZE": "2", "RANK": "2", "LOCAL_RANK": "0"}, r"RANK must be in 0\.\.1"),
    ({"WORLD_SIZE": "0", "RANK": "0", "LOCAL_RANK": "0"}, "WORLD_SIZE must be >= 1"),
])
def test_a_broken_environment_is_a_clear_error(environ, match):
    with pytest.raises(OrchardNavError, match=match):
        env_of(environ)


def test_backends_resolve_per_device_and_nccl_needs_cuda():
    cpu = torch.device("cpu")
    assert resolve_backend("auto", cpu) == "gloo" and resolve_backend("gloo", cpu) == "gloo"
    with pytest.raises(OrchardNavError, match="nccl.*CUDA"):
        resolve_backend("nccl", cpu)
    with pytest.raises(OrchardNavError, match="mpi"):
        resolve_backend("mpi", cpu)
    with pytest.raises(ValueError, match="mpi"):
        TrainerConfig(dist_backend="mpi")
    if not torch.cuda.is_available():
        two = {"WORLD_SIZE": "2", "RANK": "0", "LOCAL_RANK": "0", "MASTER_ADDR": "127.0.0.1",
               "MASTER_PORT": "1"}
        with pytest.raises(OrchardNavError, match="no CUDA"), session("cuda", "auto", two):
            pass
        with pytest.raises(OrchardNavError, match="nccl.*CUDA"), session("cpu", "nccl", two):
            pass
    assert not torch.distributed.is_initialized()


def test_single_process_commands_refuse_torchrun(tiny_dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    monkeypatch.setenv("LOCAL_RANK", "0")
    assert run(["train", "policy", "--vae", str(tmp_path), "--data", str(tiny_dataset),
                "--out", str(tmp_path / "p")]) == 2
    assert "train policy runs in one process" in capsys.readouterr().err
    assert run(["train", "baseline", "ross2013", "--data", str(tiny_dataset),
                "--out", str(tmp_path / "r")]) == 2
    assert "'ross2013' runs in one process" in capsys.readouterr().err
    monkeypatch.delenv("LOCAL_RANK")
    assert run(["train", "vae", "--data", str(tiny_dataset), "--out", str(tmp_path / "v")]) == 2
    assert "$LOCAL_RANK is not" in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


class _NotParallel(TrainTask):
    model_name = "toy"

    def __init__(self) -> None:
        self.model = nn.Linear(1, 1)


def test_a_task_that_does_not_call_net_is_refused_data_parallel(tmp_path):
    fake = Distributed(DistEnv(2, 0, 0), torch.device("cpu"), "gloo")  # refused before any collective
    data = TensorDataset(torch.zeros(4, 1), torch.zeros(4))
    with pytest.raises(OrchardNavError, match="does not train data-parallel"):
        Trainer(_NotParallel(), TrainerConfig(device="cpu"), data, None, tmp_path, dist=fake)
    # one process: the state has no rank fields, as before data-parallel training existed
    state = Trainer(_NotParallel(), TrainerConfig(device="cpu"), data, None, tmp_path).state_dict()
    assert "rank_rng" not in state and "world_size" not in state


# --- real runs on 2 gloo ranks ---------------------------------------------------------


def test_torchrun_trains_the_vae_on_two_ranks_into_one_checkpoint(tiny_dataset, tmp_path):
    cfg = tmp_path / "vae.yaml"
    save_yaml(tiny_vae_cfg(epochs=1), cfg)  # 32 px, batch 8 per rank, 48 training frames
    out = tmp_path / "vae"
    res = _torchrun(["-m", "orchardnav", "train", "vae", "--data", str(tiny_dataset), "--out",
                     str(out), "--config", str(cfg)], tmp_path)
    assert res.stdout.count("VAE run:") == 1  # rank 0 alone prints
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 1
    metrics = json.loads(lines[0])
    assert metrics["step"] == 3  # 48 frames / 2 ranks / 8 a step
    assert sorted(p.name for p in (out / "recon").iterdir()) == ["epoch_001.png"]
    state = torch.load(out / RESUME_FILE, weights_only=True)
    assert state["world_size"] == 2 and len(state["rank_rng"]) == 2 and state["finished"]
    # the checkpoint is a plain VAE's: no DDP "module." prefixes, loads in this one process
    weights = read_weights(out / "model.safetensors", "vae")
    assert set(weights) == set(VAE(TINY_VAE).state_dict())
    vae = load_model(out, "vae")
    frame = ImageFrames(FlightDataset(tiny_dataset), [0], size=32, progress=False)[0]
    x = to_model_range(frame[None].float() / 255.0)  # (1, 3, 32, 32) in [-1, 1]
    with torch.no_grad():
        recon = vae.decode(vae.encode(x)[0])
    assert recon.shape == x.shape and torch.isfinite(recon).all() and recon.abs().max() <= 1.0
    # it finished: --resume (one process now) has nothing left to do
    assert run(["train", "vae", "--data", str(tiny_dataset), "--out", str(out), "--resume",
                "--no-progress"]) == 0
    assert len((out / "metrics.jsonl").read_text().splitlines()) == 1


_LINE_SCRIPT = textwrap.dedent('''
    """2 ranks fit y = 2x - 1: a plain run, then one killed mid-epoch and resumed."""
    import json, shutil, sys
    from pathlib import Path

    import torch
    from torch import nn
    from torch.utils.data import TensorDataset

    from orchardnav.train.distributed import session
    from orchardnav.train.trainer import Trainer, TrainerConfig, TrainTask

    class Killed(Exception):
        pass

    class Line(TrainTask):
        model_name, data_parallel = "toy_line", True

        def __init__(self, noise, die_after=None):
            torch.manual_seed(0)
            self.model, self.noise, self.die_after, self.calls = nn.Linear(1, 1), noise, die_after, 0

        def prepare_batch(self, batch, train, rng):
            x, y = batch
            if train:
                self.calls += 1
                if self.die_after is not None and self.calls > self.die_after:
                    raise Killed  # on every rank at the same step, as a kill of the job would
                x = x + self.noise * torch.randn(x.shape, generator=rng)
            return x, y

        def losses(self, batch, train, rng):
            x, y = batch
            mse = torch.mean((self.net(x).squeeze(-1) - y) ** 2)
            return {"loss": mse, "mse": mse}

        def save_best(self, out_dir):
            pass

    def data(n, seed):
        g = torch.Generator().manual_seed(seed)
        x = torch.rand(n, 1, generator=g) * 2 - 1
        return TensorDataset(x, 2 * x[:, 0] - 1)

    out = Path(sys.argv[1])
    result = {}
    with session("cpu", "gloo") as dist:
        cfg = TrainerConfig(epochs=3, batch_size=4, lr=0.05, patience=0, device="cpu",
                            progress=False)
        plain = Trainer(Line(0.0), cfg, data(32, 0), data(9, 1), out / "plain", dist=dist)
        plain.fit()
        result["plain"] = [plain.task.model.weight.item(), plain.task.model.bias.item()]
        result["history"] = plain.history
        cfg = TrainerConfig(epochs=3, batch_size=4, lr=0.05, patience=0, device="cpu",
                            progress=False, checkpoint_every=1)
        full = Trainer(Line(0.1), cfg, data(35, 0), data(9, 1), out / "full", dist=dist)
        full.fit()
        killed = Trainer(Line(0.1, die_after=6), cfg, data(35, 0), data(9, 1), out / "k", dist=dist)
        try:
            killed.fit()
        except Killed:
            pass
        if dist.is_main:
            shutil.copy(out / "k" / "resume.pt", out / "mid_epoch.pt")
        dist.barrier()
        again = Trainer(Line(0.1), cfg, data(35, 0), data(9, 1), out / "k", dist=dist)
        again.fit(resume=True)
        w = [t.task.model.weight.detach().clone() for t in (full, again)]
        result["resumed_equal"] = bool(torch.equal(w[0], w[1]))
        result["steps"] = [full.global_step, again.global_step]
        # the model is the same on every rank
        result["ranks_agree"] = all(torch.equal(g, w[1]) for g in dist.all_gather_object(w[1]))
        if dist.is_main:
            (out / "result.json").write_text(json.dumps(result))
''')


class _Line(TrainTask):
    model_name = "toy_line"

    def __init__(self) -> None:
        torch.manual_seed(0)
        self.model = nn.Linear(1, 1)

    def prepare_batch(self, batch, train, rng):
        return batch

    def losses(self, batch, train, rng):
        x, y = batch
        mse = torch.mean((self.model(x).squeeze(-1) - y) ** 2)
        return {"loss": mse, "mse": mse}

    def save_best(self, out_dir):
        pass


def _line_data(n: int, seed: int) -> TensorDataset:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 1, generator=g) * 2 - 1
    return TensorDataset(x, 2 * x[:, 0] - 1)


def test_two_ranks_average_gradients_validate_alike_and_resume_mid_epoch(tmp_path):
    script = tmp_path / "line.py"
    script.write_text(_LINE_SCRIPT)
    out = tmp_path / "runs"
    _torchrun([str(script), str(out)], tmp_path)
    result = json.loads((out / "result.json").read_text())
    # 2 ranks × 4 a step = one process × 8: the same batches (strided shards), averaged gradients
    cfg = TrainerConfig(epochs=3, batch_size=8, lr=0.05, patience=0, device="cpu", progress=False)
    one = Trainer(_Line(), cfg, _line_data(32, 0), _line_data(9, 1), tmp_path / "one")
    one.fit()
    assert result["plain"] == pytest.approx([one.task.model.weight.item(), one.task.model.bias.item()],
                                            abs=1e-5)
    for ddp, single in zip(result["history"], one.history, strict=True):
        assert ddp["step"] == single["step"]
        # validation over the ranks' shards of 9 (5 + 4) is the whole set's mean
        assert ddp["val_loss"] == pytest.approx(single["val_loss"], rel=1e-4)
        assert ddp["train_loss"] == pytest.approx(single["train_loss"], rel=1e-4)
    # killed mid-epoch and resumed on 2 ranks: the uninterrupted run, bit for bit
    assert result["resumed_equal"] and result["ranks_agree"]
    assert result["steps"] == [12, 12]  # 35 → 17 a rank (one left out) → 4 steps of 4, the 1 dropped
    # that mid-epoch state does not resume on another number of ranks
    (tmp_path / "single").mkdir()
    (tmp_path / "single" / RESUME_FILE).write_bytes((out / "mid_epoch.pt").read_bytes())
    state = torch.load(out / "mid_epoch.pt", weights_only=True)
    assert state["step_in_epoch"] > 0 and state["world_size"] == 2
    assert not torch.equal(state["rank_rng"][0]["rng"], state["rank_rng"][1]["rng"])
    lone = Trainer(_Line(), cfg, _line_data(35, 0), None, tmp_path / "single")
    with pytest.raises(OrchardNavError, match="by 2 rank"):
        lone.load_resume()
