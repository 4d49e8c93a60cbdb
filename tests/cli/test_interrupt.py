"""Ctrl-C, as a terminal sends it (SIGINT to the whole process group): one line, exit code 130,
no traceback from the command or its worker processes, and a rerun goes on where it stopped."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_bad_inputs import controller_run

from orchardnav.cli.main import INTERRUPTED, interrupted_line

RESUME = "orchardnav: interrupted; rerun the same command to resume"


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    """``orchardnav ARGS`` in a session of its own, with Ctrl-C handled as at a terminal (a
    test runner started in the background may pass SIGINT on ignored)."""
    return subprocess.Popen(
        [sys.executable, "-m", "orchardnav.cli.main", *args], cwd=cwd, text=True, start_new_session=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "COLUMNS": "200"},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def interrupt(args: list[str], cwd: Path, when: str, timeout_s: float = 180.0) -> tuple[int, list[str], int]:
    """Run ``orchardnav ARGS``, send Ctrl-C to its process group once a stderr line contains
    ``when``, and return its exit code, its stderr lines and its session's id."""
    proc = _start(args, cwd)
    lines: list[str] = []
    seen = threading.Event()

    def read() -> None:
        for line in proc.stderr:  # type: ignore[union-attr]
            lines.append(line.rstrip("\n"))
            if when in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert seen.wait(timeout_s), f"{when!r} never came: {lines}"
    assert proc.poll() is None, f"ended before Ctrl-C: {lines}"
    os.killpg(proc.pid, signal.SIGINT)
    proc.stdout.read()  # type: ignore[union-attr]
    code = proc.wait(timeout=60)
    reader.join(timeout=10)
    return code, lines, proc.pid


def check_interrupted(code: int, lines: list[str], said: str) -> None:
    text = "\n".join(lines)
    assert code == INTERRUPTED, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert [ln for ln in lines if ln.startswith("orchardnav:")] == [said], text
    assert lines[-1] == said, text


def _pids_in_session(sid: int) -> list[int]:
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if os.getsid(int(pid)) == sid:
                out.append(int(pid))
        except OSError:
            continue
    return out


def test_the_line_names_what_a_rerun_does() -> None:
    assert interrupted_line("dagger") == RESUME
    assert interrupted_line("eval fly") == RESUME
    assert "--resume" in interrupted_line("train vae")
    assert "start again" in interrupted_line("world make")


def test_ctrl_c_in_dagger_is_one_line_and_the_rerun_resumes(tmp_path: Path) -> None:
    args = ["dagger", "--profile", "tiny", "--workdir", "w", "--workers", "1", "--no-progress"]
    code, lines, _ = interrupt(args, tmp_path, when="VAE:")  # iteration 0 is fitting its VAE
    check_interrupted(code, lines, RESUME)
    assert not (tmp_path / "w" / "summary.json").exists()
    done = subprocess.run([sys.executable, "-m", "orchardnav.cli.main", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "flight it0-r2-0" not in done.stderr  # the demonstration that had landed is read back
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert [r["iteration"] for r in summary["iterations"]] == [0, 1]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_in_a_pool_of_flights_ends_the_workers_and_the_rerun_flies_the_rest(tmp_path: Path) -> None:
    controller_run(tmp_path / "run")
    args = ["eval", "fly", "--controller", "run", "--out", "o", "--rows", "0,1,2,3,4,5", "--workers", "2",
            "--row-length", "6", "--image-width", "32", "--image-height", "32", "--max-time-s", "8",
            "--runtime", "torch"]
    code, lines, session = interrupt(args, tmp_path, when="flight r")  # the first flight has landed
    check_interrupted(code, lines, RESUME)
    deadline = time.monotonic() + 10
    while _pids_in_session(session) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _pids_in_session(session)  # no worker flies on
    landed = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "o" / "flights").glob("*.json")}
    assert 1 <= len(landed) < 6 and not (tmp_path / "o" / "metrics.json").exists()
    done = subprocess.run([sys.executable, "-m", "orchardnav.cli.main", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert len(json.loads((tmp_path / "o" / "metrics.json").read_text())["flights"]) == 6
    assert all((tmp_path / "o" / "flights" / k).stat().st_mtime_ns == t for k, t in landed.items())



def test_a_reader_that_closes_the_pipe_ends_the_command_quietly() -> None:
    """`orchardnav eval calibrate --help | head -40`, a help longer than what is read: once the
    reader has gone, the command stops without a traceback."""
    cmd = f"'{sys.executable}' -m orchardnav.cli.main eval calibrate --help | head -40"
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COLUMNS": "80"})
    assert "Usage: " in proc.stdout
    assert len(proc.stdout.splitlines()) == 40
    assert "Traceback" not in proc.stderr, proc.stderr
