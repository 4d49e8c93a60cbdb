"""A controller's predictions beside the pilot's commands on a recorded dataset."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pytest

from orchardnav.controller import ConstantController
from orchardnav.data import EpisodeMeta, FlightDataset, Recorder
from orchardnav.eval.predict import dataset_predictions
from orchardnav.keys import AGENT, OBS_IMAGE, OBS_STATE, PILOT
from orchardnav.tick import Tick

TICKS = 10


def _pilot_command(e: int, i: int) -> float:
    return 0.1 * e + 0.05 * i


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> FlightDataset:
    """Two raw episodes of 10 ticks: odd ticks the pilot's; the agent's know the pilot's command
    on ticks 0 and 4 only (NaN elsewhere). The frame's first pixel and the state's first value
    hold the tick index."""
    root = tmp_path_factory.mktemp("predict") / "ds"
    with Recorder(root, codec="raw") as rec:
        for e in range(2):
            rec.begin_episode(EpisodeMeta(source="sim", iteration=0, seed=e))
            for i in range(TICKS):
                image = np.zeros((8, 12, 3), np.uint8)
                image[0, 0, 0] = i
                state = np.full(6, i, np.float32)
                pilot = i % 2 == 1
                label = _pilot_command(e, i) if pilot or i in (0, 4) else math.nan
                rec.append(Tick(timestamp=i / 30, image=image, state=state, command=0.0,
                                controlled_by=PILOT if pilot else AGENT, pilot_command=label,
                                iteration=0))
            rec.end_episode()
    return FlightDataset(root)


class _Recorder:
    """Returns the tick index it reads from the frame; logs the frames and resets."""

    def __init__(self) -> None:
        self.seen: list[tuple[int, int]] = []  # (resets so far, tick)
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        i = int(obs[OBS_IMAGE][0, 0, 0])
        assert obs[OBS_STATE][0] == i  # the state of the same tick
        self.seen.append((self.resets, i))
        return i / 100


def test_a_constant_controller_beside_the_pilots_commands(dataset):
    labels, preds = dataset_predictions(ConstantController(0.3), dataset)
    want = [_pilot_command(e, i) for e in range(2) for i in range(1, TICKS, 2)]
    np.testing.assert_allclose(labels, want, rtol=1e-6)
    assert preds.shape == labels.shape and (preds == 0.3).all()


def test_agent_ticks_without_a_label_are_skipped(dataset):
    labels, _ = dataset_predictions(ConstantController(), dataset, controlled_by="agent")
    np.testing.assert_allclose(labels, [_pilot_command(e, i) for e in range(2) for i in (0, 4)], rtol=1e-6)
    labels, _ = dataset_predictions(ConstantController(), dataset, controlled_by="all", episodes=[1])
    assert len(labels) == 5 + 2


def test_each_episode_is_reset_and_seen_in_time_order(dataset):
    ctrl = _Recorder()
    labels, preds = dataset_predictions(ctrl, dataset, controlled_by="all")
    assert ctrl.resets == 2
    assert ctrl.seen == [(1, i) for i in (0, 1, 3, 4, 5, 7, 9)] + [(2, i) for i in (0, 1, 3, 4, 5, 7, 9)]
    np.testing.assert_allclose(preds[:3], [0.0, 0.01, 0.03])


def test_max_ticks_is_an_even_stride_deterministic_in_its_seed(dataset):
    a = _Recorder()
    labels, preds = dataset_predictions(a, dataset, max_ticks=4, seed=3)
    assert len(labels) == len(preds) == 4
    assert [r for r, _ in a.seen] == [1, 1, 2, 2]  # 10 pilot ticks, a stride of 2.5: both episodes
    b = _Recorder()
    dataset_predictions(b, dataset.root, max_ticks=4, seed=3)  # a path works too
    assert a.seen == b.seen
    picks = set()
    for seed in range(8):
        r = _Recorder()
        dataset_predictions(r, dataset, max_ticks=4, seed=seed)
        picks.add(tuple(r.seen))
    assert len(picks) > 1


def test_bad_arguments(dataset):
    with pytest.raises(ValueError, match="controlled_by"):
        dataset_predictions(ConstantController(), dataset, controlled_by="human")
    with pytest.raises(ValueError, match="max_ticks"):
        dataset_predictions(ConstantController(), dataset, max_ticks=0)
