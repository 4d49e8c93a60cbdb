"""A MAVLink connection through pymavlink, polled from one thread: the onboard loop's end and
the simulated vehicle's.

pymavlink because it is the reference implementation of the protocol in Python, speaks every
dialect (PX4's common, ArduPilot's) and both ends of a link, which the simulated vehicle needs;
MAVSDK only speaks as a ground station or companion. MAVLink 2 throughout.

Addresses: pymavlink's (``udpin:0.0.0.0:14540``, ``udpout:127.0.0.1:14540``, ``tcp:HOST:PORT``,
``/dev/ttyACM0``) or MAVSDK's (``udpin://0.0.0.0:14540``, ``udpout://HOST:PORT``,
``tcp://HOST:PORT``, ``serial:///dev/ttyACM0:921600``). ``udpin`` listens and answers whoever
spoke; ``udpout`` sends to the address first (as PX4 SITL sends to 14540).
"""

from __future__ import annotations

import contextlib
import os
import re
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from orchardnav.errors import OrchardNavError  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pymavlink was imported before this module
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(mavutil.current_dialect)
mav = mavutil.mavlink

ADDRESS_FORMS = ("udpin:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT", "tcpin:HOST:PORT",
                 "udpin://HOST:PORT", "udpout://HOST:PORT", "tcp://HOST:PORT",
                 "serial:///dev/ttyX[:BAUD]", "/dev/ttyX")
"""The ``--connect`` / ``--mavlink`` forms accepted."""

_NET = re.compile(r"^(udpin|udpout|udp|tcp|tcpin)(?::|://)([^:/]*):(\d+)$")


def mavlink_address(url: str) -> tuple[str, int]:
    """pymavlink's device string and baud rate (serial; else 0) of an address (module docstring)."""
    url = url.strip()
    m = _NET.match(url)
    if m:
        scheme, host, port = m.groups()
        if not 0 < int(port) < 65536:
            raise OrchardNavError(f"MAVLink address {url!r}: port {port} is not in 1–65535")
        if scheme == "udp":
            scheme = "udpin"  # MAVSDK's old udp:// listens
        return f"{scheme}:{host or '0.0.0.0'}:{port}", 0
    serial = url.removeprefix("serial://")
    if serial.startswith("/dev/"):
        path, _, baud = serial.partition(":")
        if baud and not baud.isdigit():
            raise OrchardNavError(f"MAVLink address {url!r}: baud {baud!r} is not a number")
        return path, int(baud or 57600)
    raise OrchardNavError(f"MAVLink address {url!r} is not one of {', '.join(ADDRESS_FORMS)}")


@dataclass
class Telemetry:
    """The newest of each message from the other end, with its arrival time (``time.monotonic``, s)."""

    messages: dict[str, Any] = field(default_factory=dict)
    times: dict[str, float] = field(default_factory=dict)
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)
    """``COMMAND_ACK`` result and arrival time, by command id."""

    def get(self, name: str) -> Any:
        """The newest message ``name`` (e.g. ``"ATTITUDE"``) or None."""
        return self.messages.get(name)

    def age(self, name: str, now: float) -> float:
        """Seconds since ``name`` last arrived (inf: never)."""
        t = self.times.get(name)
        return float("inf") if t is None else now - t


class MavLink:
    """One end of a MAVLink link.

    Args:
        url: the address (module docstring).
        source_system, source_component: this end's ids (a companion: 1, 191).
        peer_component: keep only messages from this component of the other end (None: all).
    """

    def __init__(self, url: str, source_system: int = 1, source_component: int = 191,
                 peer_component: int | None = None) -> None:
        device, baud = mavlink_address(url)
        self.url = url
        try:
            kw: dict[str, Any] = {"baud": baud} if baud else {}
            self.conn = mavutil.mavlink_connection(device, source_system=source_system,
                                                   source_component=source_component,
                                                   autoreconnect=True, **kw)
        except OSError as exc:
            raise OrchardNavError(f"MAVLink address {url!r}: cannot open it: {exc}") from exc
        self.conn.mav.srcSystem, self.conn.mav.srcComponent = source_system, source_component
        self.peer_component = peer_component
        self.telemetry = Telemetry()
        self.target: tuple[int, int] = (1, 1)
        """(system, component) of the other end, from its HEARTBEAT."""
        self._boot = time.monotonic()

    @property
    def mav(self) -> Any:
        """pymavlink's message sender (``link.mav.heartbeat_send(...)``)."""
        return self.conn.mav

    def time_boot_ms(self) -> int:
        """Milliseconds since this end started (``time_boot_ms`` fields)."""
        return int(1e3 * (time.monotonic() - self._boot)) & 0xFFFFFFFF

    def poll(self, limit: int = 1000) -> list[Any]:
        """Read every message waiting (at most ``limit``), without blocking; returns them."""
        out = []
        for _ in range(limit):
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ConnectionError):
                break
            if msg is None:
                break
            name = msg.get_type()
            if name == "BAD_DATA":
                continue
            if self.peer_component is not None and msg.get_srcComponent() != self.peer_component:
                continue
            now = time.monotonic()
            self.telemetry.messages[name] = msg
            self.telemetry.times[name] = now
            if name == "HEARTBEAT":
                self.target = (msg.get_srcSystem(), msg.get_srcComponent())
            elif name == "COMMAND_ACK":
                self.telemetry.acks[int(msg.command)] = (int(msg.result), now)
            out.append(msg)
        return out

    def wait_for(self, name: str, timeout_s: float, what: str = "") -> Any:
        """Poll until a message ``name`` arrives; else an error naming the address."""
        deadline = time.monotonic() + timeout_s
        seen = self.telemetry.times.get(name)
        while time.monotonic() < deadline:
            self.poll()
            if self.telemetry.times.get(name, None) != seen:
                return self.telemetry.messages[name]
            time.sleep(0.01)
        raise OrchardNavError(f"{self.url}: no {name} in {timeout_s:g} s{what}")

    def command(self, command: int, *params: float) -> None:
        """Send ``COMMAND_LONG`` (up to seven params) to the other end."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.target[0], self.target[1], command, 0, *p)

    def command_wait(self, command: int, *params: float, timeout_s: float = 3.0) -> int:
        """Send a command and wait for its ``COMMAND_ACK``; returns ``MAV_RESULT`` (an error on none)."""
        sent = time.monotonic()
        for _ in range(3):
            self.command(command, *params)
            deadline = time.monotonic() + timeout_s / 3
            while time.monotonic() < deadline:
                self.poll()
                ack = self.telemetry.acks.get(command)
                if ack is not None and ack[1] >= sent and ack[0] != mav.MAV_RESULT_IN_PROGRESS:
                    return ack[0]
                time.sleep(0.01)
        raise OrchardNavError(f"{self.url}: no COMMAND_ACK for command {command} in {timeout_s:g} s")

    def close(self) -> None:
        """Close the connection."""
        with contextlib.suppress(OSError):
            self.conn.close()
