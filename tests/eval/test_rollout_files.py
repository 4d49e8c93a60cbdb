"""A flight's result files keep its take-overs: the records in the JSON, the frames in the npz."""

import json

import numpy as np

from orchardnav.eval.rollout import (
    MAX_TAKEOVER_FRAMES,
    FlightResult,
    FlightSpec,
    load_result,
    save_result,
    takeover_record,
)
from orchardnav.pilot.shared_control import FlightLog, Takeover
from orchardnav.world.conditions import FlightConditions


def _spec(tmp_path):
    return FlightSpec(key="it1-r2-0", controller=str(tmp_path / "runs" / "x"),
                      conditions=FlightConditions(row=2, row_length=10.0))


def test_takeovers_and_their_frames_round_trip(tmp_path):
    xy = np.c_[np.linspace(-2, 10, 50), np.full(50, 15.25)]
    pilot = (np.arange(50) >= 20) & (np.arange(50) < 30)
    frames = np.random.default_rng(0).integers(0, 256, (2, 12, 16, 3), dtype=np.uint8)
    takeovers = [{"tick": 20, "x_m": 4.9, "rules": ["obstacle_ahead", "side"]},
                 {"tick": 49, "x_m": 12.0, "rules": ["collision"]}]
    res = FlightResult(_spec(tmp_path), {"outcome": "collision", "takeovers": takeovers}, xy, pilot,
                       np.zeros(50), takeovers=takeovers, takeover_frames=frames)
    save_result(tmp_path, res)
    doc = json.loads((tmp_path / "flights" / "it1-r2-0.json").read_text())
    assert doc["metrics"]["takeovers"] == takeovers
    back = load_result(tmp_path, "it1-r2-0")
    assert back.takeovers == takeovers
    assert back.takeover_frames.dtype == np.uint8 and np.array_equal(back.takeover_frames, frames)


def test_a_result_without_takeovers_and_an_older_file_read_back_empty(tmp_path):
    xy = np.c_[np.linspace(-2, 10, 5), np.zeros(5)]
    res = FlightResult(_spec(tmp_path), {"outcome": "complete"}, xy, np.zeros(5, bool), np.zeros(5))
    assert res.takeovers == [] and res.takeover_frames.shape == (0, 0, 0, 3)
    save_result(tmp_path, res)
    back = load_result(tmp_path, "it1-r2-0")
    assert back.takeovers == [] and back.takeover_frames.shape == (0, 0, 0, 3)
    # Written before take-overs were kept: no frames in the npz, no records in the metrics.
    folder = tmp_path / "flights"
    np.savez(folder / "it1-r2-0.npz", xy_world=xy, pilot=np.zeros(5, bool), commands=np.zeros(5))
    doc = json.loads((folder / "it1-r2-0.json").read_text())
    del doc["metrics"]["takeovers"]
    (folder / "it1-r2-0.json").write_text(json.dumps(doc))
    old = load_result(tmp_path, "it1-r2-0")
    assert old.takeovers == [] and old.takeover_frames.shape == (0, 0, 0, 3)
    assert old.takeover_frames.dtype == np.uint8 and np.array_equal(old.xy_world, xy)


def test_takeover_record_keeps_the_first_frames():
    n = MAX_TAKEOVER_FRAMES + 3
    takeovers = [Takeover(2 * k, 0.5 * k, ("heading",), np.full((4, 6, 3), k, np.uint8), 0.1 * k)
                 for k in range(n)]
    log = FlightLog(np.zeros((30, 2)), np.zeros(30, bool), np.zeros(30), "complete", 10.0, 1.0, n, 0,
                    [t.x_m for t in takeovers], takeovers)
    records, frames = takeover_record(log)
    assert records[3] == takeovers[3].as_dict()  # as every shared-control caller records it
    assert {k: records[3][k] for k in ("tick", "x_m", "rules", "reaction_s")} == {
        "tick": 6, "x_m": 1.5, "rules": ["heading"], "reaction_s": 0.3}
    assert len(records) == n
    collided = Takeover(1, 0.2, ("collision",), np.zeros((4, 6, 3), np.uint8))  # no reaction
    assert takeover_record(FlightLog(np.zeros((3, 2)), np.zeros(3, bool), np.zeros(3), "collision", 1.0,
                                     0.1, 0, 0, [0.2], [collided]))[0][0]["reaction_s"] is None
    assert frames.shape == (MAX_TAKEOVER_FRAMES, 4, 6, 3) and frames.dtype == np.uint8
    assert [int(f[0, 0, 0]) for f in frames] == list(range(MAX_TAKEOVER_FRAMES))
    empty = FlightLog(np.zeros((3, 2)), np.zeros(3, bool), np.zeros(3), "complete", 1.0, 0.1, 0, 0)
    records, frames = takeover_record(empty)
    assert records == [] and frames.shape == (0, 0, 0, 3) and frames.dtype == np.uint8


def test_flights_in_this_process_use_one_torch_thread_as_a_worker_does():
    import torch

    from orchardnav.eval.rollout import one_torch_thread

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with one_torch_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
