"""The generic Trainer on a toy regression task: it learns, stops early, resumes exactly."""

from __future__ import annotations

import json
import math
import warnings

import pytest
import torch
from torch import nn
from torch.utils.data import TensorDataset

from orchardnav.config import from_dict
from orchardnav.errors import OrchardNavError
from orchardnav.models.checkpoint import RESUME_FILE, read_weights, save_weights
from orchardnav.train import trainer as trainer_mod
from orchardnav.train.trainer import Trainer, TrainerConfig, TrainTask, amp_dtype, resolve_device

torch.set_num_threads(1)


class LineTask(TrainTask):
    """Fit y = 2x - 1 with one linear unit (plus noise drawn from the trainer's RNG)."""

    model_name = "toy_line"

    def __init__(self, noise: float = 0.0) -> None:
        torch.manual_seed(0)
        self.model = nn.Linear(1, 1)
        self.noise = noise

    def prepare_batch(self, batch, train, rng):
        x, y = batch
        if train and self.noise:
            x = x + self.noise * torch.randn(x.shape, generator=rng)
        return x, y

    def losses(self, batch, train, rng):
        x, y = batch
        mse = torch.mean((self.model(x).squeeze(-1) - y) ** 2)
        return {"loss": mse, "mse": mse}

    def save_best(self, out_dir):
        save_weights(self.model, out_dir / "model.safetensors", self.model_name)


def _data(n: int, seed: int) -> TensorDataset:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 1, generator=g) * 2 - 1
    return TensorDataset(x, 2 * x[:, 0] - 1)


def _cfg(**kw) -> TrainerConfig:
    base = dict(epochs=30, batch_size=8, lr=0.05, patience=0, device="cpu", progress=False)
    base.update(kw)
    return TrainerConfig(**base)


def test_learns_and_writes_run_files(tmp_path):
    task = LineTask()
    result = Trainer(task, _cfg(), _data(64, 0), _data(16, 1), tmp_path).fit()
    assert result.best_val_loss < 1e-2
    assert result.epochs_run == 30 and not result.stopped_early
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 30 and "val_loss" in json.loads(lines[-1])
    assert (tmp_path / RESUME_FILE).is_file()
    assert any((tmp_path / "tb").iterdir())
    best = read_weights(tmp_path / "model.safetensors", "toy_line")
    assert set(best) == {"weight", "bias"}


def test_early_stopping_stops_when_validation_stalls(tmp_path):
    # a validation set unrelated to the training target: it cannot keep improving
    g = torch.Generator().manual_seed(3)
    val = TensorDataset(torch.rand(16, 1, generator=g), torch.randn(16, generator=g))
    result = Trainer(LineTask(), _cfg(patience=2), _data(64, 0), val, tmp_path).fit()
    assert result.stopped_early
    assert result.epochs_run == result.best_epoch + 1 + 2


def _final_weights(out_dir):
    return read_weights(out_dir / "model.safetensors", "toy_line")["weight"]


class Killed(Exception):
    """Stands in for the process being killed."""


class DiesAfter(LineTask):
    """A LineTask whose process is 'killed' when it is about to take step ``n + 1``."""

    def __init__(self, n: int) -> None:
        super().__init__(noise=0.1)
        self.n, self.calls = n, 0

    def prepare_batch(self, batch, train, rng):
        if train:
            self.calls += 1
            if self.calls > self.n:
                raise Killed
        return super().prepare_batch(batch, train, rng)


@pytest.mark.parametrize(
    ("kill_after_steps", "checkpoint_every"),
    [(8, 0), (13, 0), (13, 1)],  # at an epoch's end, mid-epoch from the epoch's state or a step's
)
def test_resume_retraces_the_uninterrupted_run(tmp_path, kill_after_steps, checkpoint_every):
    cfg = _cfg(epochs=4, checkpoint_every=checkpoint_every)
    full = Trainer(LineTask(noise=0.1), cfg, _data(32, 0), _data(8, 1), tmp_path / "full")
    full.fit()
    killed = Trainer(DiesAfter(kill_after_steps), cfg, _data(32, 0), _data(8, 1), tmp_path / "k")
    with pytest.raises(Killed):
        killed.fit()
    again = Trainer(LineTask(noise=0.1), cfg, _data(32, 0), _data(8, 1), tmp_path / "k")
    result = again.fit(resume=True)
    assert result.epochs_run == 4
    assert again.global_step == full.global_step
    assert torch.equal(again.task.model.weight, full.task.model.weight)
    assert torch.equal(_final_weights(tmp_path / "k"), _final_weights(tmp_path / "full"))
    assert len((tmp_path / "k" / "metrics.jsonl").read_text().splitlines()) == 4
    # a finished run resumes to nothing
    done = Trainer(LineTask(noise=0.1), cfg, _data(32, 0), _data(8, 1), tmp_path / "k")
    assert done.fit(resume=True).epochs_run == 4 and done.global_step == full.global_step


def test_same_seed_same_weights(tmp_path):
    a = Trainer(LineTask(noise=0.1), _cfg(epochs=2), _data(32, 0), None, tmp_path / "a")
    b = Trainer(LineTask(noise=0.1), _cfg(epochs=2), _data(32, 0), None, tmp_path / "b")
    with pytest.warns(UserWarning, match="no validation set"):
        a.fit()
    with pytest.warns(UserWarning):
        b.fit()
    assert torch.equal(a.task.model.weight, b.task.model.weight)
    # no validation asked for (val_fraction 0): nothing to warn about
    c = Trainer(LineTask(noise=0.1), _cfg(epochs=2, val_fraction=0.0), _data(32, 0), None, tmp_path / "c")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c.fit()
    assert torch.equal(a.task.model.weight, c.task.model.weight)


def test_resume_refuses_missing_corrupt_or_foreign_state(tmp_path):
    t = Trainer(LineTask(), _cfg(epochs=1), _data(8, 0), None, tmp_path)
    with pytest.raises(OrchardNavError, match="nothing to resume"):
        t.load_resume()
    (tmp_path / RESUME_FILE).write_bytes(b"not a checkpoint")
    with pytest.raises(OrchardNavError, match="corrupt"):
        t.load_resume()
    other = LineTask()
    other.model_name = "other"
    Trainer(other, _cfg(epochs=1), _data(8, 0), _data(8, 1), tmp_path).fit()
    with pytest.raises(OrchardNavError, match="'other' run"):
        t.load_resume()


def test_nonfinite_loss_is_a_clear_error(tmp_path):
    bad = TensorDataset(torch.full((4, 1), math.inf), torch.zeros(4))
    with pytest.raises(OrchardNavError, match="loss became"), pytest.warns(UserWarning):
        Trainer(LineTask(), _cfg(epochs=1), bad, None, tmp_path).fit()


def test_config_validation_shows_the_bad_value():
    with pytest.raises(ValueError, match="-3"):
        TrainerConfig(batch_size=-3)
    with pytest.raises(ValueError, match="gpu"):
        TrainerConfig(device="gpu")
    with pytest.raises(ValueError, match="1.5"):
        TrainerConfig(val_fraction=1.5)


def test_resolve_device():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(OrchardNavError, match="no CUDA"):
            resolve_device("cuda")


def test_amp_modes_resolve_per_device_and_model(monkeypatch):
    cpu = torch.device("cpu")
    assert amp_dtype(cpu, "off") is None
    assert amp_dtype(cpu, "bf16", convolutional=False) is torch.bfloat16
    with pytest.raises(OrchardNavError, match="fp16.*CUDA"):
        amp_dtype(cpu, "fp16")
    monkeypatch.setattr(trainer_mod, "cpu_has_native_bf16", lambda: True)
    assert amp_dtype(cpu, "auto", convolutional=True) is torch.bfloat16
    assert amp_dtype(cpu, "auto", convolutional=False) is None  # an MLP stays float32
    monkeypatch.setattr(trainer_mod, "cpu_has_native_bf16", lambda: False)
    assert amp_dtype(cpu, "auto", convolutional=True) is None  # emulated bf16 is slower


def test_amp_config_reads_old_booleans_and_refuses_unknown_modes():
    assert TrainerConfig(amp=True).amp == "auto" and TrainerConfig(amp=False).amp == "off"
    assert from_dict(TrainerConfig, {"amp": True}).amp == "auto"  # a profile.yaml of before
    with pytest.raises(ValueError, match="bf32"):
        TrainerConfig(amp="bf32")


class ConvTask(LineTask):
    """A small conv net regressing an image's brightness, to compare float32 with bfloat16."""

    convolutional = True

    def __init__(self) -> None:
        torch.manual_seed(0)
        self.model = nn.Sequential(nn.Conv2d(3, 8, 3, stride=2), nn.ReLU(), nn.Conv2d(8, 8, 3),
                                   nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(8, 1))
        self.noise = 0.0

    def losses(self, batch, train, rng):
        x, y = batch
        mse = torch.mean((self.model(x).float().squeeze(-1) - y) ** 2)
        return {"loss": mse, "mse": mse}


def test_bf16_fit_tracks_float32_and_uses_channels_last(tmp_path):
    g = torch.Generator().manual_seed(0)
    brightness = torch.rand(64, generator=g)  # (N,) the target
    x = torch.rand(64, 3, 16, 16, generator=g) * brightness.view(-1, 1, 1, 1)
    data = TensorDataset(x, 4 * brightness - 2)
    curves = {}
    for mode in ("off", "bf16"):
        task = ConvTask()
        trainer = Trainer(task, _cfg(epochs=8, lr=0.01, amp=mode), data, data, tmp_path / mode)
        assert task.model[0].weight.is_contiguous(memory_format=torch.channels_last)
        trainer.fit()
        curves[mode] = [json.loads(line)["val_loss"]
                        for line in (tmp_path / mode / "metrics.jsonl").read_text().splitlines()]
    fp32, bf16 = torch.tensor(curves["off"]), torch.tensor(curves["bf16"])
    assert fp32[-1] < 0.5 * fp32[0]  # it learns at all
    # bfloat16 keeps 8 bits of mantissa: the curves agree to a few per cent of the start
    assert torch.max(torch.abs(fp32 - bf16)) < 0.05 * fp32[0], curves


class NormTask(LineTask):
    """The line task through batch normalisation, which cannot train on a batch of one."""

    model_name = "toy_norm"

    def __init__(self) -> None:
        super().__init__()
        self.model = nn.Sequential(nn.Linear(1, 4), nn.BatchNorm1d(4), nn.Linear(4, 1))


def test_a_last_batch_of_one_is_dropped_in_training(tmp_path):
    task = NormTask()
    result = Trainer(task, _cfg(epochs=2), _data(17, 0), _data(9, 1), tmp_path).fit()  # 17 = 2 × 8 + 1
    assert result.epochs_run == 2 and math.isfinite(result.best_val_loss)  # validation keeps its 9 = 8 + 1
