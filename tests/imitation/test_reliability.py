"""The imitation loop under kills and concurrent use, through the real command in subprocesses.

* one writer per workdir: a second `dagger` (or `eval fly` into a held output) is refused in one
  line naming the writer's PID and changes nothing; a killed writer's lock is taken over;
  readers (`eval plots`, `data info`) work while a run holds the workdir;
* no orphans: killing only the main process kills its roll-out workers, which write nothing
  after it; the rerun finishes with the numbers of an uninterrupted run;
* (slow) a seeded soak: 20 kills of the main process or a worker at random moments, each
  followed by a rerun, end with the uninterrupted run's summary and weights and no leftovers.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from safetensors.numpy import load_file

from orchardnav.config import save_yaml
from orchardnav.data.reader import FlightDataset
from orchardnav.imitation import PROFILE_FILE, SUMMARY_FILE, get_profile
from orchardnav.lock import LOCK_NAME, holder

CLI = [sys.executable, "-m", "orchardnav.cli.main"]
POOLED = ["--profile", "tiny", "--workers", "2", "--iterations", "0", "--demo-flights-per-row", "2",
          "--no-progress"]
"""A tiny loop whose iteration 0 flies its two demonstrations at once, in the spawn pool."""
TINY_FLIGHT = ["--row-length", "6", "--image-width", "32", "--image-height", "32", "--max-time-s", "12"]
HOLD = ("import sys, time; from orchardnav.lock import FolderLock; "
        "FolderLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(600)")
RUN_TIMEOUT_S = 600
PNG_END = b"IEND\xaeB`\x82"
"""The last bytes of a whole PNG file (its IEND chunk and CRC)."""


# -- helpers -------------------------------------------------------------------------------------


def _cli(*args: str | Path, timeout: float = RUN_TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def _dagger(workdir: Path, flags: list[str], log: Path) -> subprocess.Popen:
    """`orchardnav dagger` on ``workdir`` in the background, its output into ``log``."""
    with open(log, "a") as f:
        return subprocess.Popen([*CLI, "dagger", "--workdir", str(workdir), *flags], stdout=f,
                                stderr=subprocess.STDOUT)


def _hold(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s writer lock until killed."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(parent PID, state, start time) of a process from ``/proc/<pid>/stat``; None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text.rsplit(")", 1)[1].split()  # after "pid (comm)": the name may hold spaces
    return int(fields[1]), fields[0], int(fields[19])


def _descendants(pid: int) -> dict[int, int]:
    """Every live descendant of ``pid``: PID → start time (to tell a reused PID)."""
    table = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None and st[1] != "Z":
            table[int(entry.name)] = st
    found: dict[int, int] = {}
    parents = {pid}
    while parents:
        kids = {p for p, (ppid, _, _) in table.items() if ppid in parents and p not in found}
        found.update({p: table[p][2] for p in kids})
        parents = kids
    return found


def _workers(pid: int) -> list[int]:
    """The spawn-pool workers among ``pid``'s children."""
    out = []
    for p in _descendants(pid):
        try:
            if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes():
                out.append(p)
        except (FileNotFoundError, ProcessLookupError):
            pass
    return sorted(out)


def _alive(procs: dict[int, int]) -> list[int]:
    """Those of ``procs`` (PID → start time) still running (zombies count as dead)."""
    return [p for p, start in procs.items()
            if (st := _stat(p)) is not None and st[1] != "Z" and st[2] == start]


def _assert_no_orphans(procs: dict[int, int], within_s: float = 2.0) -> None:
    deadline = time.monotonic() + within_s
    while _alive(procs) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(procs), f"processes outlived their parent: {_alive(procs)}"


def _tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every path under ``folder`` (and itself): name → (size, mtime in ns)."""
    paths = [folder, *folder.rglob("*")]
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in paths}


def _numbers(workdir: Path) -> list[dict]:
    """The summary's per-iteration numbers, without the paths."""
    rows = json.loads((workdir / SUMMARY_FILE).read_text())["iterations"]
    return [{k: v for k, v in r.items() if k != "policy"} for r in rows]


def _weights(workdir: Path) -> dict[str, dict]:
    """Every fitted model's tensors: run folder → name → array."""
    return {str(p.parent.relative_to(workdir)): load_file(p)
            for p in sorted(workdir.glob("iter_*/*/model.safetensors"))}


def _assert_same_run(workdir: Path, reference: Path) -> None:
    """``workdir`` finished with ``reference``'s numbers, weights and episodes, and left nothing behind."""
    assert _numbers(workdir) == _numbers(reference)
    mine, theirs = _weights(workdir), _weights(reference)
    assert mine.keys() == theirs.keys()
    for run, tensors in theirs.items():
        assert mine[run].keys() == tensors.keys(), run
        for name, value in tensors.items():
            assert (mine[run][name] == value).all(), f"{run}: {name} differs"
    episodes = [len(FlightDataset(w / "dataset").episode_ids) for w in (workdir, reference)]
    assert episodes[0] == episodes[1]  # each flight aggregated once
    leftovers = [str(p.relative_to(workdir)) for p in workdir.rglob("*")
                 if ".tmp" in p.name or (p.name == "shards" and p.is_dir())]
    assert not leftovers, f"left behind: {leftovers}"
    cut = [str(p.relative_to(workdir)) for p in workdir.rglob("*.png")
           if not p.read_bytes().endswith(PNG_END)]
    assert not cut, f"truncated pictures: {cut}"
    assert holder(workdir) is None


def _one_line_naming(res: subprocess.CompletedProcess, pid: int) -> None:
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("orchardnav: error:"), res.stderr
    assert f"process {pid} " in lines[0], lines[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The pooled tiny loop, uninterrupted."""
    workdir = tmp_path_factory.mktemp("reference") / "w"
    res = _cli("dagger", "--workdir", workdir, *POOLED)
    assert res.returncode == 0, res.stderr[-3000:]
    return workdir


# -- one writer per workdir ------------------------------------------------------------------------


def test_a_second_dagger_on_a_held_workdir_is_refused_and_touches_nothing(tmp_path) -> None:
    workdir = tmp_path / "w"
    workdir.mkdir()  # a run under way: its profile (POOLED's) and an iteration's first file
    save_yaml(get_profile("tiny", iterations=0, demo_flights_per_row=2), workdir / PROFILE_FILE)
    (workdir / "iter_0").mkdir()
    (workdir / "iter_0" / "aggregate.json").write_text("{}")
    writer = _hold(workdir)
    try:
        before = _tree(workdir)
        _one_line_naming(_cli("dagger", "--workdir", workdir, *POOLED), writer.pid)
        assert _tree(workdir) == before
    finally:
        writer.kill()
        writer.wait()


def test_a_killed_writers_lock_is_taken_over(tmp_path) -> None:
    workdir = tmp_path / "w"
    workdir.mkdir()
    writer = _hold(workdir)
    writer.send_signal(signal.SIGKILL)
    writer.wait()
    assert (workdir / LOCK_NAME).read_text().strip() == str(writer.pid)  # stale: its PID, no lock
    proc = _dagger(workdir, POOLED, tmp_path / "log")
    try:
        deadline = time.monotonic() + 120
        while holder(workdir) != proc.pid and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert holder(workdir) == proc.pid, (tmp_path / "log").read_text()
        assert (workdir / LOCK_NAME).read_text() == f"{proc.pid}\n"
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("where", ["file", "folder of other things", "workers 0"])
def test_a_refused_dagger_creates_nothing(tmp_path, where) -> None:
    target = tmp_path / "w"
    flags = list(POOLED)
    if where == "file":
        target.write_text("notes")
    elif where == "folder of other things":
        target.mkdir()
        (target / "notes.txt").write_text("notes")
    else:
        flags[flags.index("--workers") + 1] = "0"
    before = _tree(tmp_path)
    res = _cli("dagger", "--workdir", target, *flags)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    why = {"file": "is a file", "folder of other things": "not empty", "workers 0": "workers must be"}
    assert why[where] in res.stderr
    assert _tree(tmp_path) == before  # no workdir, no lock file left


def test_readers_work_while_a_run_holds_the_workdir(reference, tmp_path) -> None:
    workdir = tmp_path / "w"
    shutil.copytree(reference, workdir)
    writer = _hold(workdir)
    try:
        res = _cli("eval", "plots", workdir)
        assert res.returncode == 0 and "intervention_rate.png" in res.stdout, res.stderr
        res = _cli("data", "info", workdir / "dataset")
        assert res.returncode == 0, res.stderr
        assert holder(workdir) == writer.pid
    finally:
        writer.kill()
        writer.wait()


def test_eval_fly_into_a_held_output_is_refused(reference, tmp_path) -> None:
    out = tmp_path / "eval"
    out.mkdir()
    writer = _hold(out)
    try:
        before = _tree(out)
        res = _cli("eval", "fly", "--controller", reference / "iter_0" / "policy", "--out", out,
                   "--rows", "6", "--workers", "1", *TINY_FLIGHT)
        _one_line_naming(res, writer.pid)
        assert _tree(out) == before
    finally:
        writer.kill()
        writer.wait()


# -- no orphans ---------------------------------------------------------------------------------------


def _wait_for_flying_workers(proc: subprocess.Popen, workdir: Path, timeout_s: float = 300) -> list[int]:
    """Wait until the pool's workers record flights (a shard exists); their PIDs."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before its workers flew"
        workers = _workers(proc.pid)
        if workers and list(workdir.glob("iter_*/shards/*")):
            return workers
        time.sleep(0.05)
    raise AssertionError("no worker flew in time")


def test_killing_the_parent_kills_its_workers_and_the_rerun_finishes_the_same(reference, tmp_path) -> None:
    workdir = tmp_path / "w"
    proc = _dagger(workdir, POOLED, tmp_path / "log")
    try:
        assert _wait_for_flying_workers(proc, workdir)
        children = _descendants(proc.pid)  # the workers and multiprocessing's resource tracker
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    landed = _tree(workdir)
    _assert_no_orphans(children)
    assert _tree(workdir) == landed  # nothing was written after the parent was gone
    assert holder(workdir) is None  # the dead parent's lock is free: the rerun takes it over
    res = _cli("dagger", "--workdir", workdir, *POOLED)
    assert res.returncode == 0, res.stderr[-3000:]
    _assert_same_run(workdir, reference)


# -- soak -------------------------------------------------------------------------------------------

SOAK = ["--profile", "tiny", "--workers", "2", "--iterations", "2", "--demo-flights-per-row", "2",
        "--rollout-flights-per-row", "2", "--no-progress"]
"""Three iterations (0, 1, 2) of two flights each, in the pool: kills land in flights, fits and
aggregation."""
KILLS = 20
STARTING_S = 60
"""How long a worker may outlive a parent killed while the worker was still starting: it learns
of the death in its initializer (`eval.rollout._die_with_parent`), after importing the modules
(seconds), and exits there, before any flight; one already flying dies with the parent."""


def _kill_at(proc: subprocess.Popen, workdir: Path, at_s: float, target: str) -> str:
    """SIGKILL ``target`` (``parent``, or ``worker`` when one exists) ``at_s`` after the start;
    wait for the parent's end. Returns what was killed, or ``finished``."""
    start = time.monotonic()
    while time.monotonic() - start < at_s:
        if proc.poll() is not None:
            return "finished"
        time.sleep(0.02)
    workers = _workers(proc.pid) if target == "worker" else []
    children = _descendants(proc.pid)
    if workers:
        os.kill(workers[0], signal.SIGKILL)
        try:  # the parent sees its pool broken, stops the other worker and exits
            proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError("the run hung after a worker was killed") from None
        assert proc.returncode in (0, 2), proc.returncode
    else:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    landed = _tree(workdir) if workdir.exists() else {}
    _assert_no_orphans(children, STARTING_S)
    assert (_tree(workdir) if workdir.exists() else {}) == landed, "written after the parent's end"
    return "worker" if workers else "parent"


@pytest.mark.slow
def test_soak_random_kills_end_in_the_uninterrupted_result(tmp_path) -> None:
    reference = tmp_path / "reference"
    start = time.monotonic()
    res = _cli("dagger", "--workdir", reference, *SOAK)
    duration = time.monotonic() - start
    assert res.returncode == 0, res.stderr[-3000:]
    rng = random.Random(0)
    moments = [(rng.uniform(0.02, 0.98) * duration, rng.choice(["parent", "worker"])) for _ in range(KILLS)]
    runs, workdir, log = 0, tmp_path / "w0", tmp_path / "log"
    killed = []
    for at_s, target in moments:
        proc = _dagger(workdir, SOAK, log)
        what = _kill_at(proc, workdir, at_s, target)
        killed.append((round(at_s, 1), what))
        if what == "finished" or proc.returncode == 0:  # it landed before the kill: check, start anew
            assert proc.returncode == 0, log.read_text()[-3000:]
            _assert_same_run(workdir, reference)
            runs += 1
            workdir = tmp_path / f"w{runs}"
    if workdir.exists():
        res = _cli("dagger", "--workdir", workdir, *SOAK)
        assert res.returncode == 0, res.stderr[-3000:]
        _assert_same_run(workdir, reference)
    print(f"uninterrupted {duration:.0f} s; kills {killed}; {runs} runs finished between kills")
    assert sum(what != "finished" for _, what in killed) >= KILLS // 2
