"""`orchardnav sim serve` as a process: its defaults and the documented command, briefly, and
with a signing key against clients with no key, the wrong key and the right one.

Each run is bounded by ``--max-time`` and by a subprocess timeout; in the first two nothing
listens on the vehicle's ``udpout`` port, which a UDP sender does not need.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

SERVE = [sys.executable, "-m", "orchardnav.cli.main", "sim", "serve"]
TIMEOUT_S = 60.0
"""Start-up (imports, the world) and one second of serving, on a loaded machine."""


DOCUMENTED = ("--mavlink", "udpout:127.0.0.1:14540", "--camera-out", "orchardnav://127.0.0.1:5600",
              "--row", "6")
"""docs/deploy.md's `sim serve` example."""


def _serve(*args: str, tmp_path) -> subprocess.CompletedProcess:
    return subprocess.run([*SERVE, *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=TIMEOUT_S, env={**os.environ, "PYTHONUNBUFFERED": "1"})


@pytest.mark.parametrize("args", [(), DOCUMENTED], ids=["defaults", "documented"])
def test_serve_runs_without_a_row_length(args, tmp_path):
    res = _serve(*args, "--max-time", "0.5", tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.splitlines()
    serving = next(line for line in lines if line.startswith("serving"))
    assert serving.endswith(" m") and "None" not in serving  # the preset's row length
    assert json.loads(lines[-1])["armed"] is False


def test_serve_with_a_signing_key_obeys_only_its_holder(tmp_path):
    import socket
    import time

    from orchardnav.deploy.link import mav, mavutil
    from orchardnav.deploy.signing import make_key, signing_timestamp

    key = make_key(tmp_path / "link.key")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
    log = tmp_path / "serve.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen([*SERVE, "--mavlink", f"udpout:127.0.0.1:{port}", "--signing-key",
                                 str(tmp_path / "link.key"), "--pilot", "none", "--row-length", "8",
                                 "--max-time", "30"], cwd=tmp_path, stdout=out, stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def listen(seconds: float) -> list:
        deadline, got = time.monotonic() + seconds, []
        while time.monotonic() < deadline:
            msg = client.recv_match(blocking=False)
            if msg is None:
                assert proc.poll() is None, log.read_text()[-3000:]
                time.sleep(0.005)
            elif msg.get_type() != "BAD_DATA":
                got.append(msg)
        return got

    def arm_for(seconds: float) -> list:
        got = []
        for _ in range(3):
            client.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            got += listen(seconds / 3)
        return got

    def armed(msgs: list) -> list[bool]:
        beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
        return [bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED) for m in beats]

    def sign_with(k: bytes) -> None:
        client.setup_signing(k, sign_outgoing=True, initial_timestamp=signing_timestamp())

    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not any(m.get_type() == "HEARTBEAT" for m in listen(0.2)):
            assert time.monotonic() < deadline, f"no HEARTBEAT from sim serve:\n{log.read_text()[-3000:]}"
        got = arm_for(1.5)  # unsigned: the vehicle's signed telemetry still reads
        assert not any(m.get_type() == "COMMAND_ACK" for m in got)
        assert armed(got) and not any(armed(got)), "armed by an unsigned ARM"
        sign_with(bytes(range(101, 133)))  # the wrong key: nothing the vehicle sends reads now
        arm_for(1.5)
        sign_with(key)
        beats = armed(listen(1.2))
        assert beats and not any(beats), "armed by an ARM signed with the wrong key"
        got = arm_for(1.5) + listen(1.2)  # and the next 1 Hz HEARTBEAT
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == mav.MAV_RESULT_ACCEPTED and acks[0].get_signed()
        assert armed(got)[-1]
    finally:
        proc.terminate()
        proc.wait(timeout=TIMEOUT_S)
        client.close()
    lines = log.read_text().splitlines()
    assert any(line.startswith("serving") and ", signed" in line for line in lines)
    assert json.loads(lines[-1])["armed"] is True
