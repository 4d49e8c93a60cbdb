"""MAVLink addresses: pymavlink's and MAVSDK's forms, and a clear error for anything else."""

from __future__ import annotations

import socket

import pytest

from orchardnav.deploy.link import MavLink, mavlink_address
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
