"""Torch datasets, the resized-frame cache, the episode split, augmentation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from data_helpers import frame
from torch.utils.data import DataLoader

from orchardnav.data import EpisodeMeta, FlightDataset, Recorder
from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.data.cache import FrameCache, resize_frame
from orchardnav.data.torch import (
    AugmentingCollate,
    Demonstrations,
    ImageFrames,
    Sample,
    split_episodes,
)
from orchardnav.errors import OrchardNavError
from orchardnav.keys import STATE_FLIP_SIGN
from orchardnav.tick import Tick


def test_demonstrations_are_the_pilots(dataset: Path) -> None:
    ds = FlightDataset(dataset)
    demos = Demonstrations(ds, size=32, progress=False)
    assert len(demos) == 10
    s = demos[0]
    assert isinstance(s, Sample)
    assert s.image.shape == (3, 32, 32) and s.image.dtype == torch.uint8
    assert s.state.shape == (6,) and s.state.dtype == torch.float32
    assert s.command.shape == () and s.command.dtype == torch.float32
    assert demos.index(0) == (0, 1)  # tick 1 is the first pilot tick
    assert float(s.command) == pytest.approx(-0.3)
    np.testing.assert_array_equal(s.image.numpy(), resize_frame(frame(1), 32))
    assert len(Demonstrations(ds, size=32, max_iteration=0, progress=False)) == 5
    assert len(Demonstrations(ds, size=32, controlled_by=None, progress=False)) == 20
    labels = Demonstrations(ds, size=32, controlled_by=None, label="pilot_command",
                            progress=False)
    assert float(labels[2].command) == pytest.approx(0.1)
    batch = next(iter(DataLoader(demos, batch_size=4)))
    assert isinstance(batch, Sample) and batch.image.shape == (4, 3, 32, 32)
    assert batch.command.shape == (4,)


def test_image_frames_and_cache_rebuilt_on_change(dataset: Path) -> None:
    frames = ImageFrames(FlightDataset(dataset), size=16, progress=False)
    assert len(frames) == 20 and frames[19].shape == (3, 16, 16)
    cache = FrameCache(FlightDataset(dataset), size=16, progress=False)
    assert all(cache.is_fresh(e) for e in (0, 1))
    with Recorder(dataset) as rec:
        rec.begin_episode(EpisodeMeta())
        rec.append(Tick(timestamp=0.0, image=frame(5), state=np.zeros(6), command=0.0,
                        controlled_by="pilot"))
        rec.end_episode()
    ds = FlightDataset(dataset)
    cache = FrameCache(ds, size=16, progress=False)
    assert cache.is_fresh(0) and not cache.is_fresh(2)
    assert len(ImageFrames(ds, size=16, progress=False)) == 21
    assert cache.is_fresh(2)


def test_split_is_seeded_and_by_episode(tmp_path: Path) -> None:
    from data_helpers import record

    record(tmp_path / "ds", episodes=10, ticks=2)
    ds = FlightDataset(tmp_path / "ds")
    train, val = split_episodes(ds, val_fraction=0.2, seed=3)
    assert len(val) == 2 and sorted(train + val) == list(range(10))
    assert split_episodes(ds, 0.2, seed=3) == (train, val)
    assert split_episodes(ds, 0.2, seed=4) != (train, val)
    with pytest.raises(OrchardNavError):
        split_episodes(ds, val_fraction=1.0)


def test_flip_mirrors_state_and_command() -> None:
    img = torch.zeros(2, 3, 4, 6, dtype=torch.uint8)
    img[:, :, :, 0] = 255  # a bright left column
    states = torch.tensor([[0.1, 0.2, 0.6, 0.3, 0.4, 1.8]] * 2)
    commands = torch.tensor([0.5, -0.25])
    cfg = AugmentConfig(brightness=0, contrast=0, saturation=0, sharpness=0, flip_p=1.0)
    x, s, c = augment_batch(img, states, commands, cfg, torch.Generator().manual_seed(0))
    assert x.dtype == torch.float32 and float(x.max()) == 1.0
    assert torch.all(x[:, :, :, -1] == 1.0) and torch.all(x[:, :, :, 0] == 0.0)
    torch.testing.assert_close(s, states * torch.tensor(STATE_FLIP_SIGN))
    torch.testing.assert_close(s[0], torch.tensor([-0.1, 0.2, 0.6, -0.3, -0.4, 1.8]))
    torch.testing.assert_close(c, -commands)
    keep = AugmentConfig(brightness=0, contrast=0, saturation=0, sharpness=0, flip_p=0.0)
    x, s, c = augment_batch(img, states, commands, keep, torch.Generator().manual_seed(0))
    torch.testing.assert_close(x, img.float() / 255)
    torch.testing.assert_close(s, states)
    torch.testing.assert_close(c, commands)


def test_augment_is_seeded_jitters_and_flips_half() -> None:
    g = torch.Generator().manual_seed(1)
    imgs = torch.randint(0, 256, (64, 3, 20, 24), dtype=torch.uint8, generator=g)
    states = torch.randn(64, 6, generator=g)
    commands = torch.rand(64, generator=g) + 0.1  # all positive
    cfg = AugmentConfig()
    a = augment_batch(imgs, states, commands, cfg, torch.Generator().manual_seed(7))
    b = augment_batch(imgs, states, commands, cfg, torch.Generator().manual_seed(7))
    for u, v in zip(a, b, strict=True):
        torch.testing.assert_close(u, v)
    x, s, c = a
    assert x.shape == imgs.shape and float(x.min()) >= 0.0 and float(x.max()) <= 1.0
    assert not torch.allclose(x, imgs.float() / 255)
    flipped = c < 0
    assert 16 < int(flipped.sum()) < 48
    torch.testing.assert_close(s[flipped], states[flipped] * torch.tensor(STATE_FLIP_SIGN))
    # Float input in [0, 1] gives the same as uint8.
    xf, _, _ = augment_batch(imgs.float() / 255, None, None, cfg,
                             torch.Generator().manual_seed(7))
    torch.testing.assert_close(xf, x, atol=1e-5, rtol=0)
    # The inputs are untouched.
    assert imgs.dtype == torch.uint8 and bool((commands > 0).all())


def test_augmenting_collate(dataset: Path) -> None:
    demos = Demonstrations(FlightDataset(dataset), size=16, progress=False)
    loader = DataLoader(demos, batch_size=5, collate_fn=AugmentingCollate(AugmentConfig(), 0))
    batch = next(iter(loader))
    assert batch.image.dtype == torch.float32 and batch.image.shape == (5, 3, 16, 16)
