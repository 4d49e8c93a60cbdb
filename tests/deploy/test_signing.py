"""MAVLink 2 signing: key files, the signing timestamp, `orchardnav signing`, and both ends of a
signed link refusing what is unsigned, wrongly signed or replayed. Real sockets on 127.0.0.1 only."""

from __future__ import annotations

import hashlib
import stat
import time
from collections.abc import Iterator
from typing import Any

import pytest

from orchardnav.deploy.link import MavLink, mav, mavutil
from orchardnav.deploy.signing import (
    EPOCH_2015_S,
    KEY_ENV,
    TICKS_PER_S,
    load_key,
    make_key,
    passphrase_key,
    signing_timestamp,
)
from orchardnav.errors import OrchardNavError

KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))
BUDGET_S = 2.0
"""How long a test waits for a packet over loopback, s."""
ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sign(conn: Any, key: bytes | None) -> None:
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, initial_timestamp=signing_timestamp())


def _forged(system: int, component: int, key: bytes | None, timestamp: int | None = None,
            link_id: int = 0) -> Any:
    """An encoder for messages as ``system``/``component`` (unsigned with no key)."""
    m = mav.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        m.signing.secret_key, m.signing.sign_outgoing = key, True
        m.signing.link_id = link_id
        m.signing.timestamp = signing_timestamp() if timestamp is None else timestamp
    return m


# -- key files and timestamps ---------------------------------------------------------------------


def test_the_timestamp_counts_10_us_since_2015():
    assert signing_timestamp(EPOCH_2015_S) == 0
    assert signing_timestamp(EPOCH_2015_S + 1.5) == 150_000
    assert signing_timestamp(0.0) == 0  # before 2015: not negative
    now = signing_timestamp()
    assert abs(now / TICKS_PER_S - (time.time() - EPOCH_2015_S)) < 1.0


def test_a_made_key_is_32_random_bytes_only_its_owner_may_read(tmp_path):
    path = tmp_path / "link.key"
    key = make_key(path)
    assert len(key) == 32 and path.read_bytes() == key
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_key(path) == key
    assert make_key(tmp_path / "other.key") != key
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.key", "other.key"]  # no temporary left


def test_a_key_file_is_not_overwritten_without_force(tmp_path):
    path = tmp_path / "link.key"
    key = make_key(path)
    with pytest.raises(OrchardNavError, match=r"link.key: exists; --force"):
        make_key(path)
    assert path.read_bytes() == key
    new = make_key(path, force=True)
    assert new != key and path.read_bytes() == new and stat.S_IMODE(path.stat().st_mode) == 0o600


@pytest.mark.parametrize(("content", "match"), [
    (None, "no such file"),
    (b"abc", "expected 32 bytes or 64 hex digits, got 3 bytes"),
    (bytes(33), "got 33 bytes"),
    (b"zz" * 32, "got 64 bytes"),
    (bytes(32), "all zeros"),
])
def test_a_bad_key_file_is_one_error_naming_it(tmp_path, content, match):
    path = tmp_path / "link.key"
    if content is not None:
        path.write_bytes(content)
        path.chmod(0o600)
    with pytest.raises(OrchardNavError, match=match) as err:
        load_key(path)
    assert str(path) in str(err.value)


def test_a_key_file_may_hold_hex_and_a_readable_one_is_warned_of(tmp_path):
    path = tmp_path / "link.key"
    path.write_text(KEY.hex() + "\n")
    path.chmod(0o644)
    with pytest.warns(UserWarning, match="others may read it"):
        assert load_key(path) == KEY


def test_a_passphrase_key_is_its_sha256():
    assert passphrase_key("correct horse battery") == hashlib.sha256(b"correct horse battery").digest()


# -- orchardnav signing, and the key flags ----------------------------------------------------------


def test_signing_make_writes_a_key_and_prints_it(tmp_path, capsys):
    from orchardnav.cli.main import run

    path = tmp_path / "link.key"
    assert run(["signing", "make", str(path)]) == 0
    out = capsys.readouterr().out
    key = load_key(path)
    assert f"hex:      {key.hex()}" in out
    assert run(["signing", "make", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists; --force" in err[0] and str(path) in err[0]
    assert load_key(path) == key
    assert run(["signing", "show", str(path)]) == 0
    assert key.hex() in capsys.readouterr().out


def test_signing_make_from_a_passphrase(tmp_path):
    from typer.testing import CliRunner

    from orchardnav.cli.main import app

    path = tmp_path / "link.key"
    phrase = "orchard rows at dawn 42"
    res = CliRunner().invoke(app, ["signing", "make", str(path), "--passphrase"],
                             input=f"{phrase}\n{phrase}\n")
    assert res.exit_code == 0, res.output
    assert load_key(path) == passphrase_key(phrase)


@pytest.mark.parametrize("via_env", [False, True], ids=["flag", "environment"])
@pytest.mark.parametrize("command", [
    ["sim", "serve", "--max-time", "0"],
    ["fly", "--camera", "orchardnav://127.0.0.1:1", "--controller", "no-such-run", "--max-time", "0"],
], ids=["sim serve", "fly"])
def test_a_bad_key_file_stops_a_command_with_one_line(tmp_path, capsys, monkeypatch, command, via_env):
    from orchardnav.cli.main import run

    path = tmp_path / "short.key"
    path.write_bytes(b"short")
    if via_env:
        monkeypatch.setenv(KEY_ENV, str(path))
        args = command
    else:
        args = [*command, "--signing-key", str(path)]
    assert run(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"signing key {path}:" in err[0], err


# -- the simulated vehicle refuses what is not signed with its key ---------------------------------


@pytest.fixture
def signed_vehicle() -> Iterator[tuple[Any, Any]]:
    """(a `SimVehicle` with `KEY`, a plain pymavlink client it sends to, 245/190, not yet signing)."""
    from orchardnav.deploy.vehicle import SimVehicle
    from orchardnav.sim.config import SimConfig
    from orchardnav.world.conditions import FlightConditions

    port = _free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
    vehicle = SimVehicle(f"udpout:127.0.0.1:{port}", FlightConditions(row_length=10.0, speed=1.0),
                         SimConfig(image_width=32, image_height=32), pilot=None, log=lambda _: None,
                         signing_key=KEY)
    vehicle.tick(0.0)
    _first(client)  # the client now knows where to answer
    yield vehicle, client
    vehicle.close()
    client.close()


def _first(conn: Any, name: str | None = None) -> Any:
    deadline = time.monotonic() + BUDGET_S
    while True:
        msg = conn.recv_match(blocking=False)
        if msg is not None and msg.get_type() != "BAD_DATA" and name in (None, msg.get_type()):
            return msg
        assert time.monotonic() < deadline, f"no {name or 'message'} in {BUDGET_S} s"
        time.sleep(0.002)


def _tick_until(vehicle: Any, done, seconds: float = 0.3) -> bool:
    """Tick the vehicle (a synthetic clock) for up to ``seconds`` of wall time; whether ``done()``."""
    deadline = time.monotonic() + seconds
    t = 0.0
    while time.monotonic() < deadline:
        t += 1 / 30
        vehicle.tick(t)
        if done():
            return True
        time.sleep(0.005)
    return False


def _acks(conn: Any) -> list[Any]:
    out = []
    while (msg := conn.recv_match(blocking=False)) is not None:
        if msg.get_type() == "COMMAND_ACK":
            out.append(msg)
    return out


@pytest.mark.parametrize("client_key", [None, WRONG_KEY], ids=["unsigned", "wrong key"])
def test_an_arm_without_the_key_has_no_effect(signed_vehicle, client_key):
    vehicle, client = signed_vehicle
    _sign(client, client_key)
    for _ in range(3):
        client.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert not _tick_until(vehicle, lambda: vehicle.state.armed)
    assert _acks(client) == []  # refused before it was read: no answer at all
    assert vehicle.link.conn.mav.signing.reject_count + vehicle.link.conn.mav.signing.badsig_count >= 3


def test_an_arm_with_the_key_arms_and_the_vehicle_signs_what_it_sends(signed_vehicle):
    vehicle, client = signed_vehicle
    _sign(client, KEY)
    client.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert _tick_until(vehicle, lambda: vehicle.state.armed)
    ack = _first(client, "COMMAND_ACK")
    assert ack.result == mav.MAV_RESULT_ACCEPTED and ack.get_signed()


def test_a_replayed_signed_command_is_refused(signed_vehicle):
    vehicle, client = signed_vehicle
    _sign(client, KEY)
    arm = client.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(client.mav)  # signed once
    client.write(arm)
    assert _tick_until(vehicle, lambda: vehicle.state.armed)
    client.mav.command_long_send(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0)  # disarm, signed anew
    assert _tick_until(vehicle, lambda: not vehicle.state.armed)
    client.write(arm)  # the recorded ARM again, byte for byte: its timestamp is old
    assert not _tick_until(vehicle, lambda: vehicle.state.armed)


def test_a_forged_timestamp_far_ahead_does_not_lock_the_key_holder_out(signed_vehicle):
    vehicle, client = signed_vehicle
    _sign(client, KEY)
    forger = _forged(245, 190, WRONG_KEY, timestamp=2**47, link_id=client.mav.signing.link_id)
    client.write(forger.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(forger))
    assert not _tick_until(vehicle, lambda: vehicle.state.armed, 0.1)
    client.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)  # the real one, timestamped now
    assert _tick_until(vehicle, lambda: vehicle.state.armed)


# -- the onboard end ignores a forged vehicle -------------------------------------------------------


def _heartbeat_bytes(m: Any, custom_mode: int) -> bytes:
    return m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                              mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED,
                              custom_mode, mav.MAV_STATE_ACTIVE).pack(m)


def _settle(link: MavLink, seconds: float = 0.1) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        link.poll()
        time.sleep(0.002)


@pytest.mark.parametrize("forger_key", [None, WRONG_KEY], ids=["unsigned", "wrong key"])
def test_the_onboard_link_ignores_a_forged_heartbeat(forger_key):
    port = _free_udp_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", peer_component=1, signing_key=KEY)
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    forger = _forged(1, 1, forger_key)
    try:
        other.write(_heartbeat_bytes(forger, 99))  # first, from another process's port
        _settle(link)
        assert link.telemetry.get("HEARTBEAT") is None and link.guard.peer is None  # it locked nothing
        _sign(vehicle, KEY)
        vehicle.write(_heartbeat_bytes(vehicle.mav, 1))
        deadline = time.monotonic() + BUDGET_S
        while link.telemetry.get("HEARTBEAT") is None:
            assert time.monotonic() < deadline, "the signed HEARTBEAT did not arrive"
            link.poll()
            time.sleep(0.002)
        vehicle.write(_heartbeat_bytes(forger, 99))  # forged, from the vehicle's own address
        other.write(_heartbeat_bytes(forger, 99))
        _settle(link)
        assert link.telemetry.get("HEARTBEAT").custom_mode == 1
    finally:
        for conn in (link, vehicle, other):
            conn.close()


def test_only_radio_status_passes_unsigned_and_it_makes_no_one_the_peer():
    port = _free_udp_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", signing_key=KEY)
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    unsigned = _forged(1, 1, None)
    radio = unsigned.radio_status_encode(200, 190, 255, 180, 80, 0, 0).pack(unsigned)
    try:
        vehicle.write(radio)
        _settle(link)
        assert link.guard.peer is None and link.telemetry.get("RADIO_STATUS") is None
        _sign(vehicle, KEY)
        vehicle.write(_heartbeat_bytes(vehicle.mav, 1))
        vehicle.write(radio)
        vehicle.write(_heartbeat_bytes(unsigned, 2))
        _settle(link)
        assert link.guard.peer is not None
        assert link.telemetry.get("RADIO_STATUS").rssi == 200  # as PX4 and ArduPilot accept it
        assert link.telemetry.get("HEARTBEAT").custom_mode == 1  # an unsigned HEARTBEAT is not
    finally:
        link.close()
        vehicle.close()


def test_a_key_on_one_end_only_is_named_in_the_error():
    port = _free_udp_port()
    keyed = MavLink(f"udpin:127.0.0.1:{port}", peer_component=1, signing_key=KEY)
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        vehicle.write(_heartbeat_bytes(vehicle.mav, 1))  # unsigned
        with pytest.raises(OrchardNavError, match="refused as unsigned or signed with another key"):
            keyed.wait_for("HEARTBEAT", 0.3)
    finally:
        keyed.close()
    port = _free_udp_port()
    plain = MavLink(f"udpin:127.0.0.1:{port}", peer_component=1)
    signer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    _sign(signer, KEY)
    try:
        signer.write(_heartbeat_bytes(signer.mav, 1))
        plain.wait_for("HEARTBEAT", BUDGET_S)  # a signed message reads without the key
        with pytest.raises(OrchardNavError, match="the other end signs .* give --signing-key"):
            plain.command_wait(ARM, 1, timeout_s=0.3)
    finally:
        for conn in (plain, signer, vehicle):
            conn.close()


def test_fly_and_the_vehicle_with_the_same_key_arm_and_fly(tmp_path):
    """`orchardnav fly --signing-key` against a signed `SimVehicle`, end to end in real time."""
    import json
    import os
    import socket
    import subprocess
    import sys
    import threading

    from deploy_helpers import small_vae_run

    from orchardnav.deploy.vehicle import SimVehicle
    from orchardnav.sim.config import SimConfig
    from orchardnav.world.conditions import FlightConditions

    run = small_vae_run(tmp_path / "controller")
    key = make_key(tmp_path / "link.key")
    port = _free_udp_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        cam = s.getsockname()[1]
    stop, ready, lines = threading.Event(), threading.Event(), []

    def serve() -> None:  # made, flown and closed in one thread: its renderer's GL context is the thread's
        vehicle = SimVehicle(f"udpout:127.0.0.1:{port}", FlightConditions(row_length=14.0),
                             SimConfig(image_width=48, image_height=48), None,
                             camera_out=f"orchardnav://127.0.0.1:{cam}", log=lines.append, signing_key=key)
        ready.set()
        try:
            vehicle.serve(stop.is_set)
        finally:
            lines.append(json.dumps(vehicle.summary()))
            vehicle.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    assert ready.wait(30), "the vehicle did not start"
    try:
        res = subprocess.run([sys.executable, "-m", "orchardnav.cli.main", "fly", "--connect",
                              f"udpin://127.0.0.1:{port}", "--camera", f"orchardnav://127.0.0.1:{cam}",
                              "--controller", str(run), "--arm", "--max-time", "3",
                              "--signing-key", str(tmp_path / "link.key")],
                             capture_output=True, text=True, timeout=90,
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
    finally:
        stop.set()
        thread.join(10)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "(px4, signed)" in res.stdout
    assert "armed" in lines and "mode AUTO.LOITER → OFFBOARD" in lines, lines[-10:]
