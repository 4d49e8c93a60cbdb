"""MAVLink addresses: pymavlink's and MAVSDK's forms, and a clear error for anything else; the
link on loopback unless asked, and kept to one peer. Real sockets on 127.0.0.1 only."""

from __future__ import annotations

import logging
import socket
import time
from typing import Any

import pytest

from orchardnav.deploy.link import (
    MavLink,
    Telemetry,
    check_address,
    is_loopback,
    mav,
    mavlink_address,
    mavutil,
)
from orchardnav.errors import OrchardNavError


@pytest.mark.parametrize(("url", "expected"), [
    ("udpin:0.0.0.0:14540", ("udpin:0.0.0.0:14540", 0)),
    ("udpin://0.0.0.0:14540", ("udpin:0.0.0.0:14540", 0)),
    ("udp://:14540", ("udpin:0.0.0.0:14540", 0)),
    ("udpout://127.0.0.1:14580", ("udpout:127.0.0.1:14580", 0)),
    ("tcp://127.0.0.1:5760", ("tcp:127.0.0.1:5760", 0)),
    ("serial:///dev/ttyACM0:921600", ("/dev/ttyACM0", 921600)),
    ("/dev/ttyUSB0", ("/dev/ttyUSB0", 57600)),
])
def test_addresses_in_either_form(url, expected):
    assert mavlink_address(url) == expected


@pytest.mark.parametrize(("url", "match"), [
    ("localhost", "is not one of"),
    ("http://127.0.0.1:14540", "is not one of"),
    ("udpin://0.0.0.0", "is not one of"),
    ("udpin://0.0.0.0:70000", "not in 1–65535"),
    ("serial:///dev/ttyACM0:fast", "baud"),
])
def test_a_wrong_address_is_named(url, match):
    with pytest.raises(OrchardNavError, match=match):
        mavlink_address(url)


def test_no_heartbeat_is_a_clear_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = MavLink(f"udpin:127.0.0.1:{port}")
    try:
        with pytest.raises(OrchardNavError, match="no HEARTBEAT in 0.2 s"):
            link.wait_for("HEARTBEAT", 0.2)
    finally:
        link.close()


# -- one peer, on this machine ------------------------------------------------------------------

BUDGET_S = 2.0
"""How long a test waits for a packet to arrive over loopback, s (it takes well under 1 ms)."""


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sender(port: int, system: int = 1, component: int = 1) -> Any:
    """A plain pymavlink end sending to ``port`` on loopback from a port of its own."""
    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=system,
                                      source_component=component)


def _heartbeat(conn: Any, custom_mode: int) -> None:
    conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, mav.MAV_STATE_STANDBY)


def _local_address(conn: Any) -> tuple[str, int]:
    """Where ``conn``'s packets come from (it sends from an ephemeral port on every interface)."""
    return "127.0.0.1", conn.port.getsockname()[1]


def _poll_until(link: MavLink, done, timeout_s: float = BUDGET_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, "nothing arrived"
        link.poll()
        time.sleep(0.002)


def _settle(link: MavLink, seconds: float = 0.1) -> None:
    """Poll for a while: whatever was sent has arrived and been read (or dropped)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        link.poll()
        time.sleep(0.002)


def _drain(conn: Any, seconds: float = 0.1) -> list[Any]:
    deadline, out = time.monotonic() + seconds, []
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=False)
        if msg is None:
            time.sleep(0.002)
        elif msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out


def test_the_default_addresses_are_loopback():
    import inspect

    import typer

    from orchardnav.cli import fly, sim

    connect = inspect.signature(fly.fly).parameters["connect"].default.default
    serve = typer.main.get_command(sim.app).commands["serve"]
    mavlink = next(p.default for p in serve.params if p.name == "mavlink")
    for url in (connect, mavlink):
        assert is_loopback(mavlink_address(url)[0].split(":")[1]), url
        check_address(url)  # accepted as it is


@pytest.mark.parametrize("url", ["udpin://0.0.0.0:14540", "udp://:14540", "udpin:192.168.1.20:14540",
                                 "udpout://10.0.0.2:14550", "tcp://example.com:5760", "tcpin:0.0.0.0:5760"])
def test_an_address_other_machines_can_reach_must_be_asked_for(url):
    with pytest.raises(OrchardNavError, match="not a loopback address.*--allow-remote"):
        check_address(url)
    assert check_address(url, allow_remote=True) == mavlink_address(url)


@pytest.mark.parametrize("url", ["udpin://127.0.0.1:14540", "udpout:127.0.0.5:14540", "tcp://localhost:5760",
                                 "serial:///dev/ttyACM0:921600", "/dev/ttyUSB0"])
def test_loopback_and_serial_need_no_flag(url):
    assert check_address(url) == mavlink_address(url)


def test_udpin_keeps_to_the_first_peer_and_answers_it_alone(caplog):
    port = _free_udp_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", peer_component=1)
    first, second = _sender(port), _sender(port)  # the same ids: only the address tells them apart
    try:
        _heartbeat(first, 1)
        _poll_until(link, lambda: link.telemetry.get("HEARTBEAT") is not None)
        assert link.guard.peer == _local_address(first)
        with caplog.at_level(logging.WARNING, logger="orchardnav.deploy.link"):
            for _ in range(5):
                _heartbeat(second, 2)
                _settle(link, 0.02)
        assert link.telemetry.get("HEARTBEAT").custom_mode == 1
        drops = [r for r in caplog.records if "dropped" in r.getMessage()]
        assert len(drops) == 1 and str(_local_address(second)[1]) in drops[0].getMessage()
        link.mav.statustext_send(mav.MAV_SEVERITY_INFO, b"to the peer")
        assert [m.get_type() for m in _drain(first)] == ["STATUSTEXT"]
        assert _drain(second) == []  # the reply address did not move to the last sender
        _heartbeat(first, 3)
        _poll_until(link, lambda: link.telemetry.get("HEARTBEAT").custom_mode == 3)
    finally:
        for conn in (link, first, second):
            conn.close()


def test_udpout_drops_packets_from_any_other_port():
    port = _free_udp_port()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    link = MavLink(f"udpout:127.0.0.1:{port}", peer_component=1)
    try:
        link.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        _poll_until_read(peer)
        local = link.conn.port.getsockname()
        stranger = _sender(local[1])
        _heartbeat(stranger, 2)
        _settle(link)
        assert link.telemetry.get("HEARTBEAT") is None
        _heartbeat(peer, 1)
        _poll_until(link, lambda: link.telemetry.get("HEARTBEAT") is not None)
        assert link.telemetry.get("HEARTBEAT").custom_mode == 1
        stranger.close()
    finally:
        link.close()
        peer.close()


def _poll_until_read(conn: Any) -> Any:
    """The first message ``conn`` reads (it then knows where to answer)."""
    deadline = time.monotonic() + BUDGET_S
    while (msg := conn.recv_match(blocking=False)) is None:
        assert time.monotonic() < deadline, "nothing arrived"
        time.sleep(0.002)
    return msg


def test_a_message_of_another_system_from_the_peer_is_dropped():
    port = _free_udp_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", peer_component=1)
    peer = _sender(port)
    try:
        _heartbeat(peer, 1)
        _poll_until(link, lambda: link.telemetry.get("HEARTBEAT") is not None)
        assert link.peer_system == 1
        peer.mav.srcSystem = 7  # the same address, another system
        _heartbeat(peer, 2)
        _settle(link)
        assert link.telemetry.get("HEARTBEAT").custom_mode == 1
        assert link.target == (1, 1)
    finally:
        link.close()
        peer.close()


def test_the_vehicle_obeys_only_the_address_it_sends_to(tmp_path):
    from orchardnav.deploy.vehicle import SimVehicle
    from orchardnav.sim.config import SimConfig
    from orchardnav.world.conditions import FlightConditions

    port = _free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
    vehicle = SimVehicle(f"udpout:127.0.0.1:{port}", FlightConditions(row_length=10.0, speed=1.0),
                         SimConfig(image_width=32, image_height=32), pilot=None, log=lambda _: None)
    try:
        vehicle.tick(0.0)
        _poll_until_read(client)
        stranger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.link.conn.port.getsockname()[1]}",
                                              source_system=245, source_component=190)
        for i in range(5):  # an unrelated local port: an ARM, as a client would send it
            stranger.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            time.sleep(0.01)
            vehicle.tick(0.1 * (i + 1))
        assert not vehicle.state.armed
        assert _drain(stranger) == []  # no COMMAND_ACK, and no telemetry, goes to it
        stranger.close()
        client.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + BUDGET_S
        while not vehicle.state.armed:
            assert time.monotonic() < deadline, "the client's ARM did not arrive"
            time.sleep(0.005)
            vehicle.tick(1.0)
    finally:
        vehicle.close()
        client.close()


def test_tcpin_refuses_a_connection_from_another_host_after_its_peer_dropped():
    import struct

    port = _free_udp_port()  # free for TCP too, as a rule; a clash fails loudly at bind
    link = MavLink(f"tcpin:127.0.0.1:{port}", peer_component=1)
    encoder = mav.MAVLink(None, srcSystem=1, srcComponent=1)

    def heartbeat(custom_mode: int) -> bytes:
        return encoder.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, custom_mode,
                                        mav.MAV_STATE_STANDBY).pack(encoder)

    first = socket.create_connection(("127.0.0.1", port))
    try:
        first.sendall(heartbeat(1))
        _poll_until(link, lambda: link.telemetry.get("HEARTBEAT") is not None)
        assert link.guard.peer == ("127.0.0.1", 0)
        first.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        first.close()  # a reset: the link listens again
        _settle(link)
        other = socket.socket()
        other.bind(("127.0.0.2", 0))  # another host, as loopback allows
        other.connect(("127.0.0.1", port))
        try:
            other.sendall(heartbeat(2))
            _settle(link, 0.2)
            assert link.telemetry.get("HEARTBEAT").custom_mode == 1
            assert "127.0.0.2" in link.guard.dropped
        finally:
            other.close()
    finally:
        link.close()


def test_status_text_is_the_newest_statustext_decoded_and_only_since_a_time():
    tel = Telemetry()
    assert tel.status_text() == ""
    msg = mav.MAVLink_statustext_message(mav.MAV_SEVERITY_WARNING, b"Offboard: no position\0\0\0")
    tel.messages["STATUSTEXT"], tel.times["STATUSTEXT"] = msg, 10.0
    assert tel.status_text() == "Offboard: no position"
    assert tel.status_text(since=10.0) == "Offboard: no position"
    assert tel.status_text(since=10.5) == ""  # older than what it answers
