"""Fixtures for the training tests (helpers live in train_helpers.py)."""

from __future__ import annotations

import pytest
import torch
from train_helpers import record, tiny_vae_cfg

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "ds"
    record(path)
    return path


@pytest.fixture(scope="session")
def vae_run(tiny_dataset, tmp_path_factory):
    from orchardnav.train.vae import train_vae

    return train_vae(tiny_dataset, tmp_path_factory.mktemp("runs") / "vae", tiny_vae_cfg())
