"""MAVLink 2 message signing: the key file, the signing timestamp, and what passes unsigned.

A key is the MAVLink specification's 32-byte secret, shared by both ends of a link. A key file
holds it as 32 raw bytes (what `make_key` writes, mode 0600) or as 64 hex digits. MAVProxy
(``signing setup PASSPHRASE``) and Mission Planner (its signing dialog's pass phrase) make a key
as SHA-256 of a passphrase, which `passphrase_key` does too.

The signing timestamp counts 10 µs units since 2015-01-01 00:00 UTC (the specification's). A
signed message is accepted when its signature is right and its timestamp is newer than the last
one of its stream (link id, system, component); a stream not seen before may be at most one
minute behind this end's timestamp. `check_signature` replaces pymavlink's check, which records
a stream's timestamp before it checks the signature, so that one forged message with a timestamp
far ahead would lock the real sender out.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import os
import secrets
import time
import warnings
from pathlib import Path
from typing import Any

from orchardnav.errors import OrchardNavError

KEY_BYTES = 32
"""Length of a MAVLink 2 signing key, bytes."""
KEY_ENV = "ORCHARDNAV_SIGNING_KEY"
"""Environment variable naming the key file when ``--signing-key`` is not given."""
EPOCH_2015_S = 1_420_070_400
"""2015-01-01 00:00 UTC in Unix time, s: the signing timestamp's origin."""
TICKS_PER_S = 100_000
"""Signing timestamp units per second (10 µs each)."""
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
"""How far a stream not seen before may be behind this end's timestamp: one minute."""
RADIO_STATUS = 109
"""``RADIO_STATUS`` message id."""
UNSIGNED_ALLOWED = frozenset({RADIO_STATUS})
"""Messages accepted unsigned while signing is on. PX4 and ArduPilot accept ``RADIO_STATUS``
unsigned, which telemetry radios inject and cannot sign; neither end of this link acts on it.
HEARTBEAT is not among them: the onboard loop reads the vehicle's mode and arming from it."""


def signing_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of a Unix time (default: now), 10 µs units since 2015-01-01 UTC."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - EPOCH_2015_S) * TICKS_PER_S))


def passphrase_key(passphrase: str) -> bytes:
    """SHA-256 of the UTF-8 passphrase: the key MAVProxy and Mission Planner make from it."""
    return hashlib.sha256(passphrase.encode()).digest()


def load_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (raw, or 64 hex digits); one clear error naming the file.

    A file that others may read is accepted with a warning.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise OrchardNavError(f"signing key {p}: no such file (orchardnav signing make {p} makes "
                              f"one)") from None
    except OSError as exc:
        raise OrchardNavError(f"signing key {p}: cannot read it: {exc.strerror or exc}") from None
    key = data
    if len(data) != KEY_BYTES:
        text = data.strip()
        try:
            key = bytes.fromhex(text.decode("ascii")) if len(text) == 2 * KEY_BYTES else b""
        except (UnicodeDecodeError, ValueError):
            key = b""
        if len(key) != KEY_BYTES:
            raise OrchardNavError(f"signing key {p}: expected {KEY_BYTES} bytes or {2 * KEY_BYTES} hex "
                                  f"digits, got {len(data)} bytes")
    if not any(key):
        raise OrchardNavError(f"signing key {p}: all zeros, which MAVLink reads as signing off")
    mode = p.stat().st_mode & 0o777
    if mode & 0o077:
        warnings.warn(f"signing key {p}: others may read it (mode {mode:o}); chmod 600 {p}", stacklevel=2)
    return key


def make_key(path: str | Path, force: bool = False, key: bytes | None = None) -> bytes:
    """Write a new key (default: 32 random bytes) to ``path`` with mode 0600; returns it.

    An existing file is refused unless ``force``. The key goes to a new file beside ``path``
    first (created 0600) and is then linked or moved into place, so a half-written or readable
    key never sits at ``path``.
    """
    p = Path(path)
    key = secrets.token_bytes(KEY_BYTES) if key is None else key
    if len(key) != KEY_BYTES:
        raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
    if p.is_dir():
        raise OrchardNavError(f"signing key {p}: a folder, not a file")
    if p.exists() and not force:
        raise OrchardNavError(f"signing key {p}: exists; --force replaces it (and every end using the "
                              f"old key must get the new one)")
    if not p.parent.is_dir():
        raise OrchardNavError(f"signing key {p}: no folder {p.parent}")
    tmp = p.with_name(f".{p.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key)
            f.flush()
            os.fsync(f.fileno())
        if force:
            os.replace(tmp, p)
        else:
            os.link(tmp, p)  # fails if a file appeared meanwhile
    except FileExistsError:
        raise OrchardNavError(f"signing key {p}: exists; --force replaces it") from None
    except OSError as exc:
        raise OrchardNavError(f"signing key {p}: cannot write it: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return key


def allow_unsigned(_mav: Any, msg_id: int) -> bool:
    """pymavlink's ``allow_unsigned_callback``: True for `UNSIGNED_ALLOWED` only."""
    return msg_id in UNSIGNED_ALLOWED


def check_signature(signing: Any, msgbuf: bytes | bytearray, src_system: int, src_component: int) -> bool:
    """Accept a signed message (pymavlink's ``MAVLink.check_signature`` contract).

    The signature first; only then the timestamp (newer than its stream's last, or for a new
    stream at most `NEW_STREAM_WINDOW` behind this end's), and only an accepted message moves
    the stream's timestamp and this end's.

    Args:
        signing: pymavlink's ``MAVLinkSigning`` of the receiving end.
        msgbuf: the whole packet, signature block (link id, 6-byte timestamp, 6-byte
            signature) last.
        src_system, src_component: the sender's ids from the header.
    """
    buf = bytes(msgbuf)
    expected = hashlib.sha256(signing.secret_key + buf[:-6]).digest()[:6]
    if not hmac.compare_digest(expected, buf[-6:]):
        return False
    link_id = buf[-13]
    timestamp = int.from_bytes(buf[-12:-6], "little")
    stream = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None and timestamp <= last:
        return False  # replayed, or sent out of order
    if last is None and timestamp + NEW_STREAM_WINDOW < signing.timestamp:
        return False  # a stream that starts in the past: an old recording replayed
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True
