"""Flights on Ray actors: the tiny loop gives the numbers and files the local processes give;
resume, a flight shipped without its controller's folder, the pool's failures, the benchmark.

One local Ray instance (2 CPUs) serves the module and is shut down after it. No test needs
another's files, so the module may be split over pytest-xdist workers.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys

import numpy as np
import pytest

from orchardnav.config import to_dict
from orchardnav.data.reader import FlightDataset
from orchardnav.data.schema import EPISODES_DIR, FRAMES_DIR
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import RAY_EXTRA, Backend, as_backend
from orchardnav.eval.rollout import (
    FlightSpec,
    fly_shipped,
    fly_spec,
    land,
    one_torch_thread,
    run_flights,
    spec_doc,
)
from orchardnav.eval.shipping import FolderCopy, read_folder, ship_controller, unpacked, write_folder
from orchardnav.imitation import flight_specs, get_profile, run_dagger
from orchardnav.imitation.steps import DATASET_DIR, rollout_config
from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.vae import VAEConfig
from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

pytestmark = pytest.mark.filterwarnings("ignore:no validation set")
ray = pytest.importorskip("ray")

PROFILE = get_profile("tiny", demo_flights_per_row=2)
"""The tiny loop with two demonstrations: iteration 0 keeps both actors busy."""
ON_RAY = Backend("ray", workers=2)


@pytest.fixture(scope="module")
def ray_instance():
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    yield
    ray.shutdown()


def _flight_files(workdir):
    return sorted(p.relative_to(workdir).as_posix() for p in workdir.glob("iter_*/flights/*"))


def _same_flight_files(a, b) -> None:
    if a.suffix == ".json":
        assert json.loads(a.read_text()) == json.loads(b.read_text()), a.name
    else:
        with np.load(a) as za, np.load(b) as zb:
            assert za.files == zb.files
            for k in za.files:
                assert np.array_equal(za[k], zb[k]), (a.name, k)


def test_the_tiny_loop_on_ray_gives_the_local_numbers_files_and_dataset(ray_instance, tmp_path):
    local = run_dagger(tmp_path / "local", PROFILE, workers=1, progress=False)
    on_ray = run_dagger(tmp_path / "ray", PROFILE, workers=ON_RAY, progress=False)
    assert on_ray == local  # every iteration's rates, per flight and pooled, and the labels added
    assert len(on_ray["iterations"][1]["intervention_rates"]) == 1
    names = _flight_files(tmp_path / "local")
    assert names == _flight_files(tmp_path / "ray") and len(names) == 2 * 3
    for name in names:
        _same_flight_files(tmp_path / "local" / name, tmp_path / "ray" / name)
    a, b = (FlightDataset(tmp_path / w / DATASET_DIR) for w in ("local", "ray"))
    assert len(a.episodes) == 3
    assert [e.meta.to_dict() for e in a.episodes] == [e.meta.to_dict() for e in b.episodes]
    assert a.ticks().equals(b.ticks())
    frames = [read_folder(tmp_path / w / DATASET_DIR / FRAMES_DIR) for w in ("local", "ray")]
    assert frames[0] == frames[1] and frames[0].files
    assert not (tmp_path / "ray" / "iter_0" / "shards").exists()


def test_finished_flights_are_read_back_and_a_missing_one_alone_is_flown(ray_instance, tmp_path):
    specs, cfg = flight_specs(PROFILE, 0, None), rollout_config(PROFILE)
    here, there = tmp_path / "here", tmp_path / "there"
    local = run_flights(specs, cfg, here, workers=1, progress=False)
    shutil.copytree(here / "flights", there / "flights")
    kept, again = (there / "flights" / f"{s.key}.json" for s in specs)
    stamp = kept.stat().st_mtime_ns
    again.unlink()
    results = run_flights(specs, cfg, there, workers=ON_RAY, progress=False)
    assert [r.spec.key for r in results] == [s.key for s in specs]
    assert kept.stat().st_mtime_ns == stamp and not (there / "shards" / specs[0].key).exists()
    _same_flight_files(here / "flights" / again.name, again)
    assert results[1].metrics == local[1].metrics and np.array_equal(results[1].xy_world, local[1].xy_world)
    shard = there / "shards" / specs[1].key
    assert results[1].shard == shard
    assert FlightDataset(shard).ticks().equals(FlightDataset(local[1].shard).ticks())
    assert sorted(p.name for p in (there / "shards").iterdir()) == [specs[1].key]  # nothing left aside
    stamps = {p: p.stat().st_mtime_ns for p in there.rglob("*") if p.is_file()}
    run_flights(specs, cfg, there, workers=ON_RAY, progress=False)  # all done: nothing flown
    assert stamps == {p: p.stat().st_mtime_ns for p in there.rglob("*") if p.is_file()}


def _fresh_controller(folder) -> None:
    """A VAE controller run folder for 32×32 frames, untrained weights."""
    cfg = VAEControllerConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
                              PolicyConfig(latent_dim=8, hidden=(16, 16)))
    folder.mkdir(parents=True)
    save_weights(VAEController(cfg), folder / "model.safetensors", "vae_controller")
    write_run_config(folder, RunConfig("vae_controller", to_dict(cfg)))


def test_a_shipped_flight_needs_no_controller_folder_and_lands_as_a_local_one(tmp_path):
    run = tmp_path / "run"
    _fresh_controller(run)
    spec = FlightSpec(key="it1-r2-0", controller=str(run), conditions=PROFILE.conditions.replace(row=2),
                      seed=5, iteration=1)
    cfg = rollout_config(PROFILE)
    here, there = tmp_path / "a" / "out", tmp_path / "b" / "out"  # the controller is ../../run from both
    with one_torch_thread():  # as a worker flies
        local = fly_spec(spec, cfg, here)
        shipped, doc = ship_controller(run), spec_doc(spec, there)
        shutil.move(run, tmp_path / "moved")  # the worker flies from the shipped files alone
        landed = land(there, fly_shipped(spec, cfg, doc, shipped))
    assert landed.metrics == local.metrics and np.array_equal(landed.commands, local.commands)
    assert landed.shard == there / "shards" / spec.key
    for name in (f"{spec.key}.json", f"{spec.key}.npz"):
        _same_flight_files(here / "flights" / name, there / "flights" / name)
    a, b = read_folder(local.shard), read_folder(landed.shard)
    assert a.folders == b.folders and sorted(a.files) == sorted(b.files)
    # Byte for byte, but the episode's wall-clock start and end.
    assert {k: v for k, v in a.files.items() if not k.startswith(EPISODES_DIR)} == {
        k: v for k, v in b.files.items() if not k.startswith(EPISODES_DIR)}
    assert FlightDataset(local.shard).episodes[0].meta == FlightDataset(landed.shard).episodes[0].meta


def test_a_folder_copy_keeps_its_empty_folders_and_refuses_paths_outside(tmp_path):
    src = tmp_path / "src"
    (src / "journal").mkdir(parents=True)
    (src / "frames").mkdir()
    (src / "frames" / "000000.bin").write_bytes(b"\x00\xff" * 3)
    (src / "dataset.json").write_text("{}")
    copy = read_folder(src)
    assert copy.folders == ("frames", "journal") and set(copy.files) == {"dataset.json", "frames/000000.bin"}
    dst = tmp_path / "out" / "dst"
    (dst / "old").mkdir(parents=True)  # a folder cut by a kill is replaced whole
    write_folder(copy, dst)
    assert read_folder(dst) == copy and not (dst / "old").exists()
    assert sorted(p.name for p in dst.parent.iterdir()) == ["dst"]
    with pytest.raises(OrchardNavError, match="outside"):
        write_folder(FolderCopy((), {"../escape": b""}), tmp_path / "x")
    assert not (tmp_path / "escape").exists() and not (tmp_path / ".x.tmp").exists()


def test_a_controller_ships_as_the_files_load_controller_reads(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for name, data in (("config.yaml", b"model: x\n"), ("model.safetensors", b"w"), ("resume.pt", b"big")):
        (run / name).write_bytes(data)
    shipped = ship_controller(run)
    assert set(shipped.files) == {"config.yaml", "model.safetensors"} and shipped.source == str(run)
    with unpacked(shipped) as there:
        assert sorted(p.name for p in there.iterdir()) == ["config.yaml", "model.safetensors"]
    (tmp_path / "p.onnx").write_bytes(b"graph")
    with unpacked(ship_controller(tmp_path / "p.onnx")) as there:
        assert there.name == "p.onnx" and there.read_bytes() == b"graph"
    (run / "config.yaml").unlink()
    with pytest.raises(OrchardNavError, match="config.yaml"):
        ship_controller(run)
    with pytest.raises(OrchardNavError, match="nowhere"):
        ship_controller(tmp_path / "nowhere")


def test_the_pool_reraises_a_call_s_error_and_names_a_lost_worker(ray_instance):
    from orchardnav.eval.ray_pool import RayPool, WorkerLost

    with RayPool(Backend("ray", 1), 1) as pool:
        pool.submit(int, "x")
        with pytest.raises(ValueError, match="invalid literal"):
            list(pool.results())
        pool.submit(os._exit, 3)
        with pytest.raises(WorkerLost, match="died"):
            list(pool.results())
        pool.submit(int, "1")  # its one actor is gone: refused, not dropped
        with pytest.raises(WorkerLost, match="no worker left"):
            list(pool.results())


def test_bench_rollout_on_ray(ray_instance):
    from orchardnav.bench.rollout import bench_rollout

    res = bench_rollout(workers=1, backend="ray", flights=1, record=False)
    assert res["backend"] == "ray" and res["workers"] == 1 and res["flights"] == 1
    assert res["ticks"] > 0 and res["ticks_per_s"] > 0 and res["wall_s"] > 0


def test_backend_choices_are_checked(monkeypatch):
    assert as_backend(None) == Backend() and as_backend(3) == Backend("local", 3)
    for bad, said in ((dict(kind="slurm"), "slurm"), (dict(workers=0), "workers"),
                      (dict(workers=1.5), "workers"), (dict(address="auto"), "--backend ray"),
                      (dict(kind="ray", address=" "), "--address")):
        with pytest.raises(OrchardNavError, match=said):
            Backend(**bad)
    with pytest.raises(OrchardNavError, match="workers"):
        as_backend(0)
    monkeypatch.setitem(sys.modules, "ray", None)  # as if it were not installed
    with pytest.raises(OrchardNavError, match=r"pip install 'orchardnav\[scale\]'") as err:
        as_backend(Backend("ray"))
    assert RAY_EXTRA in str(err.value) and "\n" not in str(err.value)
