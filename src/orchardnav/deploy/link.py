"""A MAVLink connection through pymavlink, polled from one thread: the onboard loop's end and
the simulated vehicle's.

pymavlink because it is the reference implementation of the protocol in Python, speaks every
dialect (PX4's common, ArduPilot's) and both ends of a link, which the simulated vehicle needs;
MAVSDK only speaks as a ground station or companion. MAVLink 2 throughout.

Addresses: pymavlink's (``udpin:127.0.0.1:14540``, ``udpout:127.0.0.1:14540``, ``tcp:HOST:PORT``,
``/dev/ttyACM0``) or MAVSDK's (``udpin://127.0.0.1:14540``, ``udpout://HOST:PORT``,
``tcp://HOST:PORT``, ``serial:///dev/ttyACM0:921600``). ``udpin`` listens; ``udpout`` sends to
the address first (as PX4 SITL sends to 14540).

One peer (docs/deploy.md, "Link security"): a network address must be a loopback one unless
``allow_remote``. The link keeps to the peer it was made with: for ``udpout`` and ``tcp`` the
address it sends to, for ``udpin`` (and ``tcpin``) the first sender of a message it accepts;
packets from any other address are dropped before they are parsed, and replies go to the peer
alone. Messages from a system other than the peer's are dropped as well. With a signing key
(`orchardnav.deploy.signing`) both ends sign everything they send and accept only what is
signed with the same key, newer than the last of its stream.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import ipaddress
import logging
import os
import re
import socket
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from orchardnav.deploy.signing import allow_unsigned, check_signature, signing_timestamp  # noqa: E402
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
MAX_DROPS_PER_READ = 256
"""Foreign datagrams dropped in one read before it gives up for this poll (a flood cannot stall
the loop)."""

log = logging.getLogger(__name__)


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


def is_loopback(host: str) -> bool:
    """``host`` is this machine only: ``localhost`` or a loopback IP address (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name: it may resolve to anything


def check_address(url: str, allow_remote: bool = False) -> tuple[str, int]:
    """`mavlink_address`, refusing a network address that is not a loopback one unless
    ``allow_remote`` (a serial device is one cable: always allowed)."""
    device, baud = mavlink_address(url)
    if baud:
        return device, baud
    host = device.split(":")[1]
    if not allow_remote and not is_loopback(host):
        raise OrchardNavError(f"MAVLink address {url!r}: {host} is not a loopback address, so other "
                              f"machines could reach the link; --allow-remote opens it (with "
                              f"--signing-key, so that only a holder of the key can command)")
    return device, baud


class PeerGuard:
    """Keeps a pymavlink network connection to one peer (module docstring).

    It replaces the connection's ``recv``: pymavlink's UDP end otherwise adds every sender to
    the addresses it answers and parses whatever arrives. Datagrams (UDP) and connections (TCP
    listen) from another address are dropped before parsing, logged once per address.

    Args:
        conn: pymavlink's connection (``mavudp``, ``mavtcpin``; others are one peer already).
        name: the address as the user gave it, for the log.
    """

    def __init__(self, conn: Any, name: str) -> None:
        self.conn, self.name = conn, name
        self.peer: tuple[str, int] | None = None
        """(host, port) the link keeps to (``tcpin``: port 0, the host alone); None: not yet."""
        self.pending: tuple[str, int] | None = None
        """Sender of the datagram being parsed while no peer is locked (``udpin``)."""
        self.dropped: set[Any] = set()
        """Addresses (and systems) already logged as dropped."""
        self.locked_by_first = False
        """True where the first sender becomes the peer (``udpin``, ``tcpin``)."""
        if isinstance(conn, mavutil.mavudp):
            if conn.udp_server:
                self.locked_by_first = True
            else:
                host, port = conn.destination_addr
                self.peer = (socket.gethostbyname(host), int(port))
            conn.recv = self._recv_udp
        elif isinstance(conn, mavutil.mavtcpin):
            self.locked_by_first = True
            self._tcp_recv = conn.recv
            conn.recv = self._recv_tcpin

    def drop(self, what: Any, why: str) -> None:
        """Log a drop once per ``what``."""
        if what not in self.dropped:
            self.dropped.add(what)
            log.warning(f"{self.name}: dropped {why} (logged once for it)")

    def lock(self) -> None:
        """Make the sender of the last accepted message the peer (a no-op once locked)."""
        if self.peer is not None or self.pending is None:
            return
        self.peer = self.pending
        if isinstance(self.conn, mavutil.mavudp):
            self.conn.clients = {self.peer}  # the only address replies go to
            self.conn.clients_last_alive = {self.peer: time.time()}
        log.info(f"{self.name}: peer {self.peer[0]}:{self.peer[1]}")

    def _recv_udp(self, n: int | None = None) -> bytes:
        conn = self.conn
        for _ in range(MAX_DROPS_PER_READ):
            try:
                data, addr = conn.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return b""
                raise
            addr = (addr[0], int(addr[1]))
            if self.peer is None:
                if addr != self.pending:  # no bytes of one sender's datagram complete another's
                    conn.mav.buf, conn.mav.buf_index = bytearray(), 0
                    self.pending = addr
                return data
            if addr == self.peer:
                return data
            self.drop(addr, f"packets from {addr[0]}:{addr[1]}, not the peer {self.peer[0]}:{self.peer[1]}")
        return b""

    def _recv_tcpin(self, n: int | None = None) -> bytes:
        conn = self.conn
        if conn.port is None:
            try:
                sock, addr = conn.listen.accept()
            except OSError:
                return b""
            if self.peer is not None and addr[0] != self.peer[0]:
                self.drop(addr[0], f"a connection from {addr[0]}, not the peer {self.peer[0]}")
                sock.close()
                return b""
            sock.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            mavutil.set_close_on_exec(sock.fileno())
            conn.port, conn.fd = sock, sock.fileno()
            self.pending = (addr[0], 0)
        return self._tcp_recv(n)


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

    def status_text(self, since: float = float("-inf")) -> str:
        """The newest STATUSTEXT's words, if one arrived at ``since`` (``time.monotonic``, s) or
        later; "" otherwise. Its NUL padding is dropped, bytes are decoded."""
        msg, t = self.messages.get("STATUSTEXT"), self.times.get("STATUSTEXT")
        if msg is None or t is None or t < since:
            return ""
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        return text.rstrip("\0")


class MavLink:
    """One end of a MAVLink link.

    Args:
        url: the address (module docstring).
        source_system, source_component: this end's ids (a companion: 1, 191).
        peer_component: keep only messages from this component of the other end (None: all).
        peer_system: keep only messages from this system (None: the system of the first
            message kept).
        signing_key: the 32-byte MAVLink 2 signing key (`orchardnav.deploy.signing.load_key`):
            everything sent is signed, and only messages signed with it are kept (but
            `signing.UNSIGNED_ALLOWED`); None: no signing.
        allow_remote: a network address need not be a loopback one.
    """

    def __init__(self, url: str, source_system: int = 1, source_component: int = 191,
                 peer_component: int | None = None, *, peer_system: int | None = None,
                 signing_key: bytes | None = None, allow_remote: bool = False) -> None:
        device, baud = check_address(url, allow_remote)
        self.url = url
        try:
            kw: dict[str, Any] = {"baud": baud} if baud else {}
            self.conn = mavutil.mavlink_connection(device, source_system=source_system,
                                                   source_component=source_component,
                                                   autoreconnect=True, **kw)
        except OSError as exc:
            raise OrchardNavError(f"MAVLink address {url!r}: cannot open it: {exc}") from exc
        self.conn.mav.srcSystem, self.conn.mav.srcComponent = source_system, source_component
        self.guard = PeerGuard(self.conn, url)
        self.signed = signing_key is not None
        if signing_key is not None:
            self.conn.setup_signing(bytes(signing_key), sign_outgoing=True,
                                    allow_unsigned_callback=allow_unsigned,
                                    initial_timestamp=signing_timestamp())
            self.conn.mav.check_signature = functools.partial(check_signature, self.conn.mav.signing)
        elif not baud and not is_loopback(device.split(":")[1]):
            log.warning(f"{url}: open to other machines and unsigned: whoever speaks first may "
                        f"command; give --signing-key")
        self.signed_seen = 0
        """Signed messages read by an end without a key."""
        self.peer_component = peer_component
        self.peer_system = peer_system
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
        if self.signed:  # the timestamp follows the clock, as the specification asks
            signing = self.conn.mav.signing
            signing.timestamp = max(signing.timestamp, signing_timestamp())
        for _ in range(limit):
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ConnectionError):
                break
            if msg is None:
                break
            name = msg.get_type()
            if name == "BAD_DATA":  # also a bad signature, or unsigned while signing is on
                continue
            if not self.signed and msg._header.incompat_flags & mav.MAVLINK_IFLAG_SIGNED:
                self.signed_seen += 1
            if self.peer_component is not None and msg.get_srcComponent() != self.peer_component:
                continue
            if not self._from_peer(msg):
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

    def _from_peer(self, msg: Any) -> bool:
        """The message is the peer's: its system, and (while the first sender is to become the
        peer) a signed one where signing is on. The first such message locks the peer."""
        system = msg.get_srcSystem()
        if self.guard.peer is None and self.guard.locked_by_first:
            if self.signed and not msg.get_signed():
                return False  # an unsigned RADIO_STATUS makes no one the peer
            self.guard.lock()
        if self.peer_system is None:
            self.peer_system = system
        if system != self.peer_system:
            self.guard.drop(("system", system), f"messages of system {system}, not the peer's "
                                                f"{self.peer_system}")
            return False
        return True

    def _signing_hint(self) -> str:
        """Why nothing may have come: a key on one end only, or two different keys."""
        if self.signed:
            refused = self.conn.mav.signing.reject_count
            return (f"; {refused} messages refused as unsigned or signed with another key (is the same "
                    f"--signing-key set on both ends?)") if refused else ""
        if self.signed_seen:
            return "; the other end signs what it sends, so it ignores this one: give --signing-key"
        return ""

    def wait_for(self, name: str, timeout_s: float, what: str = "") -> Any:
        """Poll until a message ``name`` arrives; else an error naming the address."""
        deadline = time.monotonic() + timeout_s
        seen = self.telemetry.times.get(name)
        while time.monotonic() < deadline:
            self.poll()
            if self.telemetry.times.get(name, None) != seen:
                return self.telemetry.messages[name]
            time.sleep(0.01)
        raise OrchardNavError(f"{self.url}: no {name} in {timeout_s:g} s{what}{self._signing_hint()}")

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
        raise OrchardNavError(f"{self.url}: no COMMAND_ACK for command {command} in {timeout_s:g} s"
                              f"{self._signing_hint()}")

    def close(self) -> None:
        """Close the connection."""
        with contextlib.suppress(OSError):
            self.conn.close()
