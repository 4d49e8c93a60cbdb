"""Flights in parallel processes: the pilot demonstrating, the agent under the pilot's watch, or
the agent alone.

Each flight is a `FlightSpec`. `run_flights` flies a list of them in a spawn pool (MuJoCo's EGL
contexts don't survive a fork): every worker builds its own env and loads the controller from
its run folder once, records every tick into its own one-episode dataset (a *shard*,
``<out>/shards/<key>/``) and writes the flight's track and metrics to ``<out>/flights/<key>.json``
and ``.npz``, the JSON last. A flight whose JSON exists is done and is not flown again, so a
killed batch resumes where it stopped.

On a Ray backend (`eval.backend.Backend`) the workers are Ray actors, which may run on other
machines: each is sent its controller's files once (`eval.shipping`), records a flight into a
folder of its own and sends the shard's files, track and metrics back; this process writes them
into ``<out>`` with the same code as a local flight (`land`), so the files are the same.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import json
import logging
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.config import from_dict, to_dict
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.errors import OrchardNavError
from orchardnav.eval.backend import Backend, Workers, as_backend, default_workers
from orchardnav.eval.latency import controller_backend
from orchardnav.eval.metrics import flight_metrics
from orchardnav.eval.runtime import GRAPHS_DIR, check_runtime, flown_as
from orchardnav.eval.shipping import (
    FolderCopy,
    ShippedController,
    read_folder,
    ship_controller,
    unpacked,
    write_folder,
)
from orchardnav.models.builtin import is_builtin
from orchardnav.models.registry import load_controller
from orchardnav.paths import resolved_path, stored_path
from orchardnav.pilot.shared_control import FlightLog, PilotConfig, SimulatedPilot, fly
from orchardnav.progress import interactive, progress_bar
from orchardnav.sim.config import SimConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.world.conditions import FlightConditions

log = logging.getLogger(__name__)

MAX_TAKEOVER_FRAMES = 8
"""Camera frames kept per flight, one per take-over: the first ones (a flight's files stay small)."""

MODES = ("demonstrate", "shared", "alone")
"""``demonstrate``: the pilot flies the whole row; ``shared``: the agent flies, the pilot takes
over when unsafe (a roll-out of Algorithm 1); ``alone``: the agent flies, nobody watches."""


@dataclass(frozen=True)
class FlightSpec:
    """One flight to fly."""

    key: str
    """Unique name of the flight in its batch (file names), e.g. ``it1-r3-0``."""
    mode: str = "shared"
    """One of ``MODES``."""
    controller: str | None = None
    """Run folder of the learned controller (``load_controller``); None when demonstrating."""
    controller_name: str = "vae"
    """Name recorded with the episode (``EpisodeMeta.controller``)."""
    conditions: FlightConditions = field(default_factory=FlightConditions)
    """Where and how it is flown: orchard, row, season, light, weather, speed, height."""
    seed: int = 0
    """Seeds the flight (disturbances, start) and the pilot."""
    iteration: int = 0
    """Imitation iteration recorded with every tick."""
    tags: tuple[str, ...] = ()
    """Episode tags."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.mode != "demonstrate" and not self.controller:
            raise ValueError(f"a {self.mode!r} flight needs a controller run folder")
        if not self.key or "/" in self.key:
            raise ValueError(f"key must be a non-empty file name, got {self.key!r}")

    def reset_options(self) -> dict[str, Any]:
        """The env's ``reset`` options for this flight."""
        return to_dict(self.conditions)


@dataclass(frozen=True)
class RolloutConfig:
    """How flights are flown and recorded (the same for every flight of a batch)."""

    sim: SimConfig = field(default_factory=SimConfig)
    """The simulated drone and camera."""
    pilot: PilotConfig = field(default_factory=PilotConfig)
    """The simulated pilot."""
    record: bool = True
    """Record every tick into the flight's shard dataset."""
    codec: str = "jpeg"
    """Frame codec of the shards."""
    runtime: str = "auto"
    """What the controller flies on (`orchardnav.eval.runtime.RUNTIMES`): ``auto`` flies a neural
    controller's exported graph on onnxruntime where it is installed, else torch."""
    assist: str | None = None
    """A risk monitor's run folder (``orchardnav monitor fit``): under shared control it watches
    the agent's frames and alerts the pilot, who then reacts sooner (`pilot.shared_control.fly`);
    None: no monitor."""
    assist_hold_s: float = 2.0
    """How long one alarm keeps the pilot alerted, s."""

    def __post_init__(self) -> None:
        check_runtime(self.runtime)
        if self.assist is not None and not (Path(self.assist) / "config.yaml").is_file():
            raise OrchardNavError(f"{self.assist}: not a monitor run folder (no config.yaml); "
                                  "make one with orchardnav monitor fit")
        if not self.assist_hold_s > 0:
            raise ValueError(f"assist_hold_s must be > 0, got {self.assist_hold_s}")


def no_frames() -> np.ndarray:
    """The empty stack of take-over frames, (0, 0, 0, 3) uint8."""
    return np.zeros((0, 0, 0, 3), dtype=np.uint8)


@dataclass
class FlightResult:
    """A flown flight: its spec, metrics and per-tick track."""

    spec: FlightSpec
    metrics: dict[str, Any]
    """``eval.metrics.flight_metrics`` plus ``outcome``, ``time_s``, ``row``, ``takeovers``."""
    xy_world: np.ndarray
    """(N, 2) positions, world ENU, m."""
    pilot: np.ndarray
    """(N,) True where the pilot flew."""
    commands: np.ndarray
    """(N,) commands that flew."""
    shard: Path | None = None
    """The flight's one-episode dataset, when recorded."""
    takeovers: list[dict[str, Any]] = field(default_factory=list)
    """Each failure of the agent (a take-over, or a collision while it flew), in flight order:
    ``{"tick": int, "x_m": float, "rules": [str]}`` (`pilot.shared_control.Takeover` without its frame)."""
    takeover_frames: np.ndarray = field(default_factory=no_frames)
    """(K, H, W, 3) uint8 camera frames of the first K ≤ `MAX_TAKEOVER_FRAMES` take-overs;
    (0, 0, 0, 3) when there are none."""


def takeover_record(flight: FlightLog) -> tuple[list[dict[str, Any]], np.ndarray]:
    """A flight's take-overs as plain data, and the frames of the first `MAX_TAKEOVER_FRAMES`.

    Returns:
        `orchardnav.pilot.step.Takeover.as_dict` per take-over, as every shared-control caller
        records it (``reaction_s``: how long the rules had held, s; None for a collision), and
        the (K, H, W, 3) uint8 frames.
    """
    records = [t.as_dict() for t in flight.takeovers]
    kept = flight.takeovers[:MAX_TAKEOVER_FRAMES]
    frames = np.stack([t.frame for t in kept]).astype(np.uint8) if kept else no_frames()
    return records, frames


# -- one flight (runs in a worker) ---------------------------------------------------------------

_ENV: dict[str, Any] = {}
_CONTROLLERS: dict[str, Any] = {}
_MONITORS: dict[str, Any] = {}


def _env(sim_cfg: SimConfig):

    key = json.dumps(to_dict(sim_cfg), sort_keys=True)
    if key not in _ENV:
        for env in _ENV.values():
            env.close()
        _ENV.clear()
        _ENV[key] = OrchardRowEnv(sim_config=sim_cfg)
    return _ENV[key]


def _controller(run_dir: str):

    if is_builtin(run_dir):  # nothing on disk: one per name, `reset` at each flight
        return _cached_controller((str(run_dir), 0), lambda: load_controller(run_dir))
    path = str(Path(run_dir).resolve())
    # an exported .onnx file, or a run folder
    weights = Path(path) if Path(path).is_file() else Path(path) / "model.safetensors"
    return _cached_controller((path, os.stat(weights).st_mtime_ns), lambda: load_controller(path))


def _shipped_controller(shipped: ShippedController):
    """`_controller` for a worker that was sent the controller's files: loaded once per version."""

    def load():
        with unpacked(shipped) as path:
            return load_controller(path)

    return _cached_controller((shipped.source, shipped.stamp), load)


def _cached_controller(key: tuple[str, int], load: Callable[[], Any]):
    """The controller under ``key`` (its source and its weights' mtime, ns): ``load()``-ed once
    per version, the previous one forgotten."""
    if key not in _CONTROLLERS:
        _CONTROLLERS.clear()
        _CONTROLLERS[key] = load()
    return _CONTROLLERS[key]


def fly_alone(env, agent, seed: int, options: dict[str, Any], on_tick=None) -> FlightLog:
    """The agent flies the row with nobody watching, until a collision, the end or the time limit."""
    return fly(env, agent, None, seed, options, on_tick)


Flier = Callable[[FlightSpec, "RolloutConfig", Any, Any, "Recorder | None", "EpisodeMeta | None"],
                 FlightLog]
"""Flies one flight: ``(spec, cfg, env, agent, recorder, meta) -> FlightLog``. With a recorder it
begins the flight's episode (``meta``) and records every tick; `fly_spec` ends it if it is open."""


def simulated_flier(spec: FlightSpec, cfg: RolloutConfig, env: Any, agent: Any, rec: Recorder | None,
                    meta: EpisodeMeta | None) -> FlightLog:
    """The flight with the simulated pilot (`pilot.shared_control.fly`), or the agent alone."""
    on_tick = None
    if rec is not None:
        rec.begin_episode(meta)  # type: ignore[arg-type]
        on_tick = rec.append
    if spec.mode == "alone":
        return fly_alone(env, agent, spec.seed, spec.reset_options(), on_tick)
    pilot = SimulatedPilot(cfg.pilot, seed=spec.seed, ctrl_dt=cfg.sim.ctrl_dt)
    alert = None
    if cfg.assist is not None and spec.mode == "shared":
        monitor = _monitor(cfg.assist)
        monitor.reset()
        alert = lambda obs: monitor.alarm(monitor.score(obs))  # noqa: E731
    return fly(env, agent if spec.mode == "shared" else None, pilot, spec.seed, spec.reset_options(), on_tick,
               alert=alert, alert_hold_s=cfg.assist_hold_s)


def _monitor(run_dir: str):
    """The risk monitor of ``run_dir``, loaded once per worker."""
    path = str(Path(run_dir).resolve())
    if path not in _MONITORS:
        from orchardnav.models.monitor import load_monitor

        _MONITORS.clear()
        _MONITORS[path] = load_monitor(path)
    return _MONITORS[path]


def fly_spec(spec: FlightSpec, cfg: RolloutConfig, out_dir: Path,
             flier: Flier = simulated_flier, fly_as: str | None = None) -> FlightResult:
    """Fly one flight in this process (``flier``: who flies it), record it, and write its result
    files; ``fly_as``: what flies for ``spec.controller`` (its exported graph: `eval.runtime`)."""

    out_dir = Path(out_dir)
    done = load_result(out_dir, spec.key)
    if done is not None:
        return done
    env = _env(cfg.sim)
    agent = _controller(fly_as or spec.controller) if spec.controller else None
    shard = out_dir / "shards" / spec.key
    result = fly_recorded(spec, cfg, env, agent, shard, spec_doc(spec, out_dir), flier)
    save_result(out_dir, result)
    return result


def fly_recorded(spec: FlightSpec, cfg: RolloutConfig, env: Any, agent: Any, shard: Path,
                 doc: dict[str, Any], flier: Flier = simulated_flier) -> FlightResult:
    """Fly one flight and, with ``cfg.record``, record it into the one-episode dataset ``shard``.

    Args:
        env, agent: the env to fly in and the controller (None when demonstrating).
        shard: the folder of the flight's dataset (one left by a cut flight is flown again).
        doc: ``spec_doc(spec, out_dir)`` of the folder the flight's files belong to: the
            episode's metadata says where its controller is from there.
    """
    if shard.exists():
        shutil.rmtree(shard)  # a flight cut by a kill: fly it again from the start
    rec = meta = None
    if cfg.record:
        shard.parent.mkdir(parents=True, exist_ok=True)
        rec = Recorder(shard, codec=cfg.codec, fsync_interval_s=None)
        meta = EpisodeMeta.simulated(
            spec.conditions, controller="expert" if agent is None else spec.controller_name,
            checkpoint=doc["controller"], seed=spec.seed, iteration=spec.iteration,
            tags=(*spec.tags, f"flight:{spec.key}"), config=doc,
        )

    try:
        flight = flier(spec, cfg, env, agent, rec, meta)
        # Failures are judged on the agent's ticks only: a demonstration has none.
        judged = flight.pilot if spec.mode != "demonstrate" else np.ones(flight.ticks, bool)
        metrics = flight_metrics(flight.xy_world[:, 0], judged, flight.outcome, flight.distance)
        if spec.mode == "demonstrate":
            metrics.update(intervention_rate=None, interventions=0, interventions_per_100m=None)
        takeovers, frames = takeover_record(flight)
        metrics.update(time_s=flight.time, row=flight.row, takeovers=takeovers)
        if agent is not None:
            metrics["runtime"] = controller_backend(agent)
        if cfg.assist is not None:
            metrics["alarms"] = flight.alarms
        if rec is not None and rec.episode_id is not None:
            rec.end_episode(extra={k: metrics[k] for k in ("outcome", "distance_m", "interventions")})
    finally:
        if rec is not None:
            rec.close()
    return FlightResult(spec, metrics, flight.xy_world, flight.pilot, flight.commands,
                        shard if cfg.record else None, takeovers, frames)


# -- one flight far away (a Ray actor) ------------------------------------------------------------


@dataclass
class ShippedFlight:
    """A flight flown where ``<out>`` is not: its result (no shard path) and its shard's files."""

    result: FlightResult
    shard: FolderCopy | None
    """The shard dataset's tree (`shipping.read_folder`); None when not recorded."""


def fly_shipped(spec: FlightSpec, cfg: RolloutConfig, doc: dict[str, Any],
                controller: ShippedController | None) -> ShippedFlight:
    """Fly one flight with the simulated pilot in a worker that may share no file system with
    the caller: the controller comes as its files, the shard is recorded into a temporary folder
    and comes back as files; `land` writes them. The env and controller stay for the next flight."""
    env = _env(cfg.sim)
    agent = _shipped_controller(controller) if controller is not None else None
    if spec.controller and is_builtin(spec.controller):  # nothing to ship
        agent = _controller(spec.controller)
    with tempfile.TemporaryDirectory(prefix="orchardnav-flight-") as tmp:
        result = fly_recorded(spec, cfg, env, agent, Path(tmp) / spec.key, doc)
        tree = read_folder(result.shard) if result.shard is not None else None
    return ShippedFlight(dataclasses.replace(result, shard=None), tree)


def land(out_dir: Path, flight: ShippedFlight) -> FlightResult:
    """Write a shipped flight into ``out_dir`` as `fly_spec` writes a local one: the shard, then
    the result files (the JSON last)."""
    result = flight.result
    if flight.shard is not None:
        shard = Path(out_dir) / "shards" / result.spec.key
        write_folder(flight.shard, shard)
        result = dataclasses.replace(result, shard=shard)
    save_result(out_dir, result)
    return result


# -- result files --------------------------------------------------------------------------------


def save_result(out_dir: Path, result: FlightResult) -> None:
    """``flights/<key>.npz`` (track, take-over frames) then ``flights/<key>.json`` (spec +
    metrics, whose ``takeovers`` are ``result.takeovers``), atomically."""
    folder = Path(out_dir) / "flights"
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{result.spec.key}.npz.tmp"
    with open(tmp, "wb") as f:
        np.savez(f, xy_world=result.xy_world, pilot=result.pilot, commands=result.commands,
                 takeover_frames=result.takeover_frames)
    os.replace(tmp, folder / f"{result.spec.key}.npz")
    metrics = {**result.metrics, "takeovers": result.takeovers}
    doc = {"spec": spec_doc(result.spec, out_dir), "metrics": metrics,
           "shard": stored_path(result.shard, out_dir) if result.shard else None}
    tmp = folder / f".{result.spec.key}.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, folder / f"{result.spec.key}.json")


def load_result(out_dir: Path, key: str) -> FlightResult | None:
    """The saved result of flight ``key`` in ``out_dir``, or None if it was not finished.

    Files written before take-overs were kept read back with none (no frames, no records).
    """
    folder = Path(out_dir) / "flights"
    path = folder / f"{key}.json"
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    with np.load(folder / f"{key}.npz") as z:
        xy, pilot, commands = z["xy_world"], z["pilot"], z["commands"]
        frames = z["takeover_frames"] if "takeover_frames" in z.files else no_frames()
    spec = from_dict(FlightSpec, doc["spec"])
    if spec.controller:
        spec = dataclasses.replace(spec, controller=str(resolved_path(spec.controller, out_dir)))
    return FlightResult(spec, doc["metrics"], xy, pilot, commands,
                        resolved_path(doc["shard"], out_dir) if doc.get("shard") else None,
                        list(doc["metrics"].get("takeovers", [])), frames)


def spec_doc(spec: FlightSpec, out_dir: Path) -> dict[str, Any]:
    """``spec`` as plain data with its controller's path relative to ``out_dir``."""
    doc = to_dict(spec)
    if spec.controller:
        doc["controller"] = stored_path(spec.controller, out_dir)
    return doc


def _differences(a: FlightSpec, b: FlightSpec) -> list[str]:
    """The fields in which two specs differ, their controllers compared as resolved paths."""
    da, db = ({**to_dict(x), "controller": x.controller and str(resolved_path(x.controller, "."))}
              for x in (a, b))
    return sorted(k for k in da if da[k] != db[k])


# -- many flights --------------------------------------------------------------------------------


PR_SET_PDEATHSIG = 1
"""``prctl`` option (linux/prctl.h): the signal a process gets when its parent dies."""


def _die_with_parent(parent_pid: int) -> None:
    """Have the kernel SIGKILL this worker when its parent dies, and leave now if it already has.

    A worker whose parent was killed would otherwise fly on at full CPU and write flights into a
    workdir nobody owns any more (or that a rerun now writes). Linux only; elsewhere a worker
    checks its parent before each flight (`_work`). The signal fires when the *thread* that
    started the worker ends: `run_flights` starts them from its calling thread, which outlives
    the pool.
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            log.warning("prctl(PR_SET_PDEATHSIG) failed: %s", os.strerror(ctypes.get_errno()))
    # The parent may have died before prctl ran: then this process was already re-parented.
    if os.getppid() != parent_pid:
        os._exit(1)


def _init_worker(parent_pid: int) -> None:
    """Tie the worker's life to its parent's; one torch thread per worker: a worker is one
    core's renderer and controller.

    (MuJoCo's GL backend needs nothing here: the parent chose it in ``orchardnav.sim`` and the
    spawned worker inherits its environment.)
    """
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent answers Ctrl-C (`_sigint_ignored`)
    _init_actor()


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Fly with one torch thread, as every worker does (`_init_worker`), then restore the count.

    A flight flown in this process then computes its commands as a worker would; and two torch
    threads on a busy 2-core machine spin-wait on each other (a tiny network took 95 ms a frame).
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _init_actor() -> None:
    """One torch thread: a worker, pool process or Ray actor (which Ray ends with its driver), is
    one core's renderer and controller."""
    import torch

    torch.set_num_threads(1)


def _work(args: tuple[FlightSpec, RolloutConfig, str, int, str | None]) -> FlightResult:
    spec, cfg, out_dir, parent_pid, flown = args
    if os.getppid() != parent_pid:  # orphaned (no parent-death signal on this OS): write nothing
        os._exit(1)
    return fly_spec(spec, cfg, Path(out_dir), fly_as=flown)


def _done(result: FlightResult, bar: Any) -> None:
    """Count a finished flight: on the bar on a terminal, else as one log line."""
    bar.update()
    if not interactive():
        m = result.metrics
        rate = m.get("intervention_rate")
        log.info("flight %s: %s after %.1f m%s", result.spec.key, m["outcome"], m["distance_m"],
                 "" if rate is None else f", {100 * rate:.1f} % pilot")


def check_workers(workers: int | None) -> int:
    """The number of roll-out processes: ``workers``, or one per core when None; < 1 is an error."""
    if workers is None:
        return default_workers()
    if workers < 1:
        raise OrchardNavError(f"workers must be ≥ 1, got {workers}")
    return workers


def run_flights(
    specs: Sequence[FlightSpec],
    cfg: RolloutConfig,
    out_dir: str | Path,
    workers: Workers = None,
    progress: bool = True,
    desc: str = "flights",
    flier: Flier | None = None,
) -> list[FlightResult]:
    """Fly ``specs`` (resuming: finished flights are read back, not flown) in ``workers`` processes.

    Args:
        specs: the flights; keys must be unique.
        cfg: how to fly and record.
        out_dir: where ``flights/`` and ``shards/`` go.
        workers: processes (default: the number of cores); 1 flies in this process. Or a
            `Backend`: ``Backend("ray", …)`` flies every flight on Ray actors, and the files come
            back here, the same as the local processes write them.
        progress: a tqdm bar over the flights.
        flier: who flies each flight (`Flier`), in this process one after the other (a person at
            the sticks); None: the simulated pilot, in ``workers`` processes.

    Returns:
        The results in the order of ``specs``.
    """

    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"flight keys must be unique, got {keys}")
    backend = as_backend(workers)
    processes = check_workers(backend.workers) if backend.kind == "local" else None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, FlightResult] = {}
    todo = []
    for s in specs:
        done = load_result(out_dir, s.key)
        if done is None:
            todo.append(s)
        elif differ := _differences(done.spec, s):
            raise OrchardNavError(
                f"{out_dir}: holds flight {s.key} flown otherwise (differs in {differ}); "
                f"pick another output folder for these flights"
            )
        else:
            results[s.key] = done
    bar = progress_bar(total=len(specs), initial=len(results), desc=desc, disable=not progress, leave=False)

    def landed(r: FlightResult) -> None:
        results[r.spec.key] = r
        _done(r, bar)

    try:
        # what each controller flies as (its exported graph), made once here for every worker
        flown = flown_as([s.controller for s in todo if s.controller], cfg.runtime,
                         (cfg.sim.image_height, cfg.sim.image_width), out_dir / GRAPHS_DIR)
        if todo and (flier is not None or processes == 1 or (processes is not None and len(todo) == 1)):
            with one_torch_thread():  # as in a worker: the same numbers whoever flies it
                for s in todo:
                    landed(fly_spec(s, cfg, out_dir, flier or simulated_flier, flown.get(s.controller or "")))
        elif todo and processes is not None:
            _fly_in_processes(todo, cfg, out_dir, processes, landed, flown)
        elif todo and cfg.assist is not None:
            raise OrchardNavError("assisted flights (a risk monitor) fly on local workers only, "
                                  "not on Ray")
        elif todo:  # a Ray backend: every flight on an actor, even one
            _fly_on_ray(todo, cfg, out_dir, backend, landed, flown)
    except BrokenProcessPool as exc:
        raise OrchardNavError(
            f"{out_dir}: a flight's worker process died ({exc}); the flights that landed are kept, "
            f"rerun to fly the rest"
        ) from None
    finally:
        bar.close()
    return [results[k] for k in keys]


def _fly_in_processes(todo: list[FlightSpec], cfg: RolloutConfig, out_dir: Path, workers: int,
                      landed: Callable[[FlightResult], None], flown: dict[str, str]) -> None:
    """Fly ``todo`` in a spawn pool of ``workers`` processes; ``landed`` gets each result as it
    lands; ``flown``: what each controller flies as (`eval.runtime.flown_as`)."""
    # An executor, not multiprocessing.Pool: a Pool whose worker is killed replaces it and
    # waits for the lost flight forever; the executor raises BrokenProcessPool.
    ctx = mp.get_context("spawn")
    me = os.getpid()
    with ProcessPoolExecutor(min(workers, len(todo)), mp_context=ctx, initializer=_init_worker,
                             initargs=(me,)) as pool:
        with _sigint_ignored():  # the first submit spawns the workers: born ignoring Ctrl-C
            futures = [pool.submit(_work, (s, cfg, str(out_dir), me, flown.get(s.controller or "")))
                       for s in todo]
        try:
            for future in as_completed(futures):
                landed(future.result())
        except KeyboardInterrupt:
            # Ctrl-C: stop now. A flight cut in the air left no result file (the JSON is written
            # last) and its shard is flown again from the start, so a rerun resumes cleanly.
            _end_workers(pool)
            raise
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)  # flights in the air still land
            raise


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT for a moment (in the main thread): a process spawned meanwhile inherits
    the ignoring through ``exec`` and so never prints a traceback of its own on Ctrl-C, from its
    first import on; the parent alone answers Ctrl-C (`_end_workers`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _end_workers(pool: ProcessPoolExecutor) -> None:
    """End the pool's workers now, the flights in the air with them, and cancel the rest."""
    terminate = getattr(pool, "terminate_workers", None)  # Python ≥ 3.14
    if terminate is not None:
        terminate()
        return
    for process in list((pool._processes or {}).values()):  # no public way before 3.14
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _fly_on_ray(todo: list[FlightSpec], cfg: RolloutConfig, out_dir: Path, backend: Backend,
                landed: Callable[[FlightResult], None], flown: dict[str, str]) -> None:
    """Fly ``todo`` on Ray actors (`fly_shipped`), writing each flight here as it lands (`land`);
    each controller goes as the files of what it flies as (``flown``)."""
    # Imported here: Ray is an optional extra, imported only when a Ray backend is asked for.
    from orchardnav.eval.ray_pool import RayPool, WorkerLost, cluster_cpus, connect

    connect(backend)
    with RayPool(backend, min(backend.workers or cluster_cpus(), len(todo)), initializer=_init_actor) as pool:
        # Each controller's files go to the object store once, whatever the number of flights.
        shipped = {run: pool.put(ship_controller(flown.get(run, run)))
                   for run in dict.fromkeys(s.controller for s in todo) if run and not is_builtin(run)}
        for s in todo:
            pool.submit(fly_shipped, s, cfg, spec_doc(s, out_dir), shipped.get(s.controller or ""))
        try:
            for flight in pool.results():
                landed(land(out_dir, flight))
        except BaseException as exc:
            for flight in pool.landing():  # flights in the air still land
                land(out_dir, flight)
            if isinstance(exc, WorkerLost):
                raise OrchardNavError(
                    f"{out_dir}: {exc} during a flight; the flights that landed are kept, rerun to fly "
                    f"the rest"
                ) from None
            raise
