"""Camera sources for the onboard loop (`open_camera`): each reads its camera on a background
thread and the loop takes the newest frame; and the simulator's side of its frame stream
(`FrameServer`).

Frames are (H, W, 3) uint8 RGB, read-only, each with its arrival time on `time.monotonic`, s.
A live source that reads no frame for 1 s has failed, and `CameraSource.wait_first` raises its
error. After a source ends or fails, `CameraSource.latest` keeps returning its last frame, whose
age is what the watchdog (`orchardnav.deploy.watchdog`) sees as a stall.

Source strings, as ``--camera`` takes them:

* ``orchardnav://HOST:PORT``: the simulator's frame stream (below), a TCP client that tries to
  connect every 0.2 s until the server is up, and again whenever the server goes away.
* ``N`` or ``/dev/videoN``: a V4L2 device, through OpenCV.
* a pipeline containing `` ! ``: GStreamer through OpenCV, ending in ``appsink`` (needs an
  OpenCV built with GStreamer).
* ``rtsp://``, ``rtp://``, ``udp://``, ``http://``, ``https://``: a network stream, through
  OpenCV's FFmpeg backend.
* ``realsense`` or ``realsense:SERIAL``: an Intel RealSense colour stream, 640×480 RGB8 at
  30 Hz (needs ``pyrealsense2``).
* the path of an existing file: a video, played at its own frame rate and held on its last frame
  at the end.

Frame stream (``orchardnav://``): the server sends each client a sequence of frames, each a
32-byte little-endian header followed by the pixels, H·W·3 bytes RGB, row-major:

====== ======= =====================================================
offset type    field
====== ======= =====================================================
0      4 bytes magic ``b"ONFR"``
4      uint16  version, 1
6      uint16  height H, px (1 to 4096)
8      uint16  width W, px (1 to 4096)
10     uint8   channels, 3
11     uint8   padding, 0
12     float64 stamp: the frame's time on the sender's clock, s
20     uint64  frame index: +1 per frame sent; a client that fell behind sees gaps
28     uint32  payload size, bytes (H·W·3)
====== ======= =====================================================
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self
from urllib.parse import urlsplit

import numpy as np

from orchardnav.errors import OrchardNavError

log = logging.getLogger(__name__)

SCHEME = "orchardnav://"
"""The frame stream's URL scheme."""
MAGIC = b"ONFR"
"""The first four bytes of every frame on the stream."""
VERSION = 1
"""The stream's format version."""
HEADER = struct.Struct("<4sHHHBxdQI")
"""A frame's header: magic, version, height, width, channels, pad, stamp, index, payload bytes."""
MAX_SIDE = 4096
"""The largest frame height or width on the stream, px."""
RETRY_S = 0.2
"""Wait between a stream client's attempts to connect, s."""
STALL_S = 1.0
"""A live source that reads no frame for this long has failed, s."""
SEND_TIMEOUT_S = 2.0
"""A stream client that takes longer than this to take one frame is dropped, s."""
_POLL_S = 0.1
"""How often a blocked socket wakes to see whether it was closed, s."""
_JOIN_S = 2.0
"""How long `close` waits for a reader or sender thread to end, s."""

NETWORK_SCHEMES = ("rtsp://", "rtp://", "udp://", "http://", "https://")
"""Schemes read through OpenCV's FFmpeg backend."""
ACCEPTED = ("orchardnav://HOST:PORT (the simulator's frame stream), a V4L2 device (0, /dev/video0), "
            "a GStreamer pipeline ('... ! appsink'), a network stream (rtsp://, rtp://, udp://, "
            "http(s)://), realsense or realsense:SERIAL, or the path of a video file")
"""The source strings `open_camera` takes, for error messages."""
_STREAM_FORM = "expected orchardnav://HOST:PORT, e.g. orchardnav://127.0.0.1:5600"


def parse_stream_url(url: str) -> tuple[str, int]:
    """``orchardnav://HOST:PORT`` → (HOST, PORT); port 0 lets a server pick a free port."""
    if not isinstance(url, str) or not url.startswith(SCHEME):
        raise OrchardNavError(f"frame stream {url!r} has the wrong scheme; {_STREAM_FORM}")
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError as e:
        raise OrchardNavError(f"frame stream {url!r} has a bad port ({e}); {_STREAM_FORM}") from e
    if port is None:
        raise OrchardNavError(f"frame stream {url!r} has no port; {_STREAM_FORM}")
    if not parts.hostname:
        raise OrchardNavError(f"frame stream {url!r} has no host; {_STREAM_FORM} "
                              "(0.0.0.0 serves on every interface)")
    if parts.username is not None or parts.path not in ("", "/") or parts.query or parts.fragment:
        raise OrchardNavError(f"frame stream {url!r} has more than a host and port; {_STREAM_FORM}")
    return parts.hostname, port


class CameraSource:
    """Frames from one camera, read on a background thread; the loop takes the newest.

    A subclass reads in `_run` until `_stop` is set, hands each frame to `_deliver` and frees
    its device in `_release`; an exception from `_run` is the source's error.
    """

    name: str
    """The source string it was opened from."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._cond = threading.Condition()
        self._latest: tuple[np.ndarray, float, int] | None = None
        self._count = 0
        self._error: OrchardNavError | None = None
        self._closed = False
        self._note = ""
        """What the reader last ran into while no frame comes, for the timeout's message."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name=f"camera {name}", daemon=True)

    def latest(self) -> tuple[np.ndarray, float, int] | None:
        """The newest frame, (H, W, 3) uint8 RGB; its arrival time on `time.monotonic`, s; and a
        counter, +1 per frame received. None before the first frame."""
        with self._cond:
            return self._latest

    @property
    def error(self) -> OrchardNavError | None:
        """Why the reader stopped; None while it reads, and after a video file's end."""
        with self._cond:
            return self._error

    def wait_first(self, timeout_s: float) -> None:
        """Block until the first frame, for at most ``timeout_s``, s; raise at once if the reader
        failed."""
        if not (isinstance(timeout_s, int | float) and math.isfinite(timeout_s) and timeout_s >= 0):
            raise OrchardNavError(f"wait_first's timeout_s must be a number >= 0, s, got {timeout_s!r}")
        with self._cond:
            self._cond.wait_for(lambda: self._latest is not None or self._error is not None
                                or self._closed, timeout_s)
            if self._error is not None:
                raise self._error
            if self._latest is not None:
                return
            if self._closed:
                raise OrchardNavError(f"camera {self.name} was closed before its first frame")
            note = f" ({self._note})" if self._note else ""
        raise OrchardNavError(f"camera {self.name} delivered no frame in {timeout_s:g} s{note}")

    def close(self) -> None:
        """Stop the reader and free the camera; idempotent."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(_JOIN_S)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        raise NotImplementedError

    def _release(self) -> None:
        """Free the device; runs on the reader thread once `_run` has returned."""

    def _deliver(self, frame: np.ndarray) -> None:
        """Hand on a frame, (H, W, 3) uint8 RGB; it becomes read-only."""
        frame.flags.writeable = False
        now = time.monotonic()
        with self._cond:
            self._count += 1
            self._latest = (frame, now, self._count)
            self._cond.notify_all()

    def _main(self) -> None:
        try:
            self._run()
            if self._count == 0 and not self._stop.is_set():
                raise OrchardNavError(f"camera {self.name} ended before its first frame")
        except Exception as e:  # the reader's error is the source's: wait_first and error give it
            if not self._stop.is_set():
                err = e if isinstance(e, OrchardNavError) else OrchardNavError(
                    f"camera {self.name} failed: {type(e).__name__}: {e}")
                log.warning("%s", err)
                with self._cond:
                    self._error = err
                    self._cond.notify_all()
        finally:
            try:
                self._release()
            except Exception as e:  # the device is gone either way; say so, and end the thread
                log.warning("camera %s: freeing the device failed: %s", self.name, e)


class _StreamCamera(CameraSource):
    """The client of a `FrameServer`: connects, and reconnects while open."""

    def __init__(self, url: str) -> None:
        host, port = parse_stream_url(url)
        if port == 0:
            raise OrchardNavError(f"camera {url}: port 0 is for a server to pick a port; "
                                  "give the server's port")
        super().__init__(url)
        self._addr = (host, port)
        self._start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                sock = socket.create_connection(self._addr, timeout=STALL_S)
            except OSError as e:
                self._note = f"cannot connect: {e}"
                self._stop.wait(RETRY_S)
                continue
            log.info("camera %s: connected", self.name)
            self._note = "connected, no frame yet"
            with sock:
                sock.settimeout(_POLL_S)
                self._read_frames(sock)
            if not self._stop.is_set():
                log.info("camera %s: the server went away, reconnecting", self.name)
                self._stop.wait(RETRY_S)

    def _read_frames(self, sock: socket.socket) -> None:
        """Read frames until the connection drops or the source closes."""
        while True:
            head = self._recv(sock, HEADER.size)
            if head is None or not head:
                return
            if len(head) < HEADER.size:
                if not MAGIC.startswith(bytes(head[:len(MAGIC)])):
                    raise self._not_a_stream(head)
                return
            magic, version, h, w, channels, _stamp, _index, size = HEADER.unpack(head)
            if magic != MAGIC:
                raise self._not_a_stream(head)
            if version != VERSION:
                raise OrchardNavError(f"camera {self.name}: the stream is version {version}, "
                                      f"expected version {VERSION}")
            if channels != 3:
                raise OrchardNavError(f"camera {self.name}: a frame of {channels} channels, "
                                      "expected 3 (RGB)")
            if not (1 <= h <= MAX_SIDE and 1 <= w <= MAX_SIDE):
                raise OrchardNavError(f"camera {self.name}: a {h}x{w} frame, expected 1 to "
                                      f"{MAX_SIDE} px a side")
            if size != h * w * 3:
                raise OrchardNavError(f"camera {self.name}: a payload of {size} bytes for a "
                                      f"{h}x{w}x3 frame, expected {h * w * 3}")
            payload = self._recv(sock, size)
            if payload is None or len(payload) < size:
                return
            self._deliver(np.frombuffer(payload, np.uint8).reshape(h, w, 3))

    def _recv(self, sock: socket.socket, n: int) -> bytearray | None:
        """``n`` bytes, fewer if the connection dropped, None if the source closed."""
        buf = bytearray(n)
        view = memoryview(buf)
        got = 0
        while got < n:
            if self._stop.is_set():
                return None
            try:
                k = sock.recv_into(view[got:])
            except TimeoutError:
                continue
            except OSError as e:
                self._note = f"connection lost: {e}"
                break
            if k == 0:
                break
            got += k
        return buf if got == n else buf[:got]

    def _not_a_stream(self, head: bytearray) -> OrchardNavError:
        return OrchardNavError(f"camera {self.name}: the server does not send an orchardnav frame "
                               f"stream: it began {bytes(head[:16])!r}, expected the magic {MAGIC!r}")


def _import_cv2(src: str) -> Any:
    try:
        import cv2
    except ImportError as e:
        raise OrchardNavError(f"camera {src!r} needs OpenCV, which is not installed: "
                              "pip install 'orchardnav[deploy]'") from e
    return cv2


def _capture(src: str, target: int | str, api_name: str, params: Sequence[int] = ()) -> Any:
    """An open cv2.VideoCapture of ``target`` through the backend ``api_name`` (``CAP_V4L2``…)."""
    cv2 = _import_cv2(src)
    api = getattr(cv2, api_name)
    cap = cv2.VideoCapture(target, api, list(params)) if params else cv2.VideoCapture(target, api)
    if not cap.isOpened():
        cap.release()
        raise OrchardNavError(f"camera {src!r} did not open through OpenCV ({api_name}): "
                              f"in use, unplugged or not a camera? Expected {ACCEPTED}")
    return cap


def _to_rgb(cv2: Any, img: np.ndarray, src: str) -> np.ndarray:
    """OpenCV's BGR, BGRA or grey image → (H, W, 3) uint8 RGB."""
    if img.dtype != np.uint8:
        raise OrchardNavError(f"camera {src}: frames of {img.dtype}, expected 8-bit colour")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class _OpenCVCamera(CameraSource):
    """A source read through cv2.VideoCapture: a device, a pipeline, a network stream or a file.

    A network stream is opened on the reader thread (opening can take seconds), the rest at
    once, so a device that does not open fails in `open_camera`.
    """

    def __init__(self, src: str, open_capture: Callable[[], Any], *, file: bool = False,
                 open_now: bool = True) -> None:
        super().__init__(src)
        self._open_capture = open_capture
        self._file = file
        self._cap = open_capture() if open_now else None
        self._start()

    def _run(self) -> None:
        cv2 = _import_cv2(self.name)
        if self._cap is None:
            self._cap = self._open_capture()
        if self._file:
            self._play(cv2, self._cap)
        else:
            self._stream(cv2, self._cap)

    def _stream(self, cv2: Any, cap: Any) -> None:
        last_ok = time.monotonic()
        while not self._stop.is_set():
            ok, img = cap.read()
            if ok and img is not None:
                self._deliver(_to_rgb(cv2, img, self.name))
                last_ok = time.monotonic()
            elif time.monotonic() - last_ok > STALL_S:
                raise OrchardNavError(f"camera {self.name} read no frame for {STALL_S:g} s "
                                      "(unplugged, or the stream ended)")
            else:
                self._stop.wait(0.01)

    def _play(self, cv2: Any, cap: Any) -> None:
        """Deliver the file's frames at its frame rate, not as fast as they decode."""
        fps = cap.get(cv2.CAP_PROP_FPS)
        if not (math.isfinite(fps) and 0 < fps <= 1000):
            log.warning("camera %s: the file states no usable frame rate (%s), playing at 30 fps",
                        self.name, fps)
            fps = 30.0
        start = None
        i = 0
        while not self._stop.is_set():
            ok, img = cap.read()
            if not ok or img is None:
                log.info("camera %s: the end of the file after %d frames", self.name, i)
                return
            rgb = _to_rgb(cv2, img, self.name)
            now = time.monotonic()
            if start is None:
                start = now
            elif self._stop.wait(max(0.0, start + i / fps - now)):
                return
            self._deliver(rgb)
            i += 1

    def _release(self) -> None:
        if self._cap is not None:
            self._cap.release()


class _RealSenseCamera(CameraSource):
    """An Intel RealSense colour stream, 640×480 RGB8 at 30 Hz, through pyrealsense2."""

    def __init__(self, src: str, serial: str | None) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError as e:
            raise OrchardNavError(f"camera {src!r} needs pyrealsense2, which is not installed: "
                                  "pip install pyrealsense2") from e
        super().__init__(src)
        config = rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.color, 640, 480, rs.format.rgb8, 30)
        self._pipeline = rs.pipeline()
        try:
            self._pipeline.start(config)
        except RuntimeError as e:
            raise OrchardNavError(f"camera {src!r} did not start: {e} (is a RealSense plugged in"
                                  f"{', with that serial' if serial else ''}?)") from e
        self._start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frames = self._pipeline.wait_for_frames(int(STALL_S * 1000))
            except RuntimeError as e:
                raise OrchardNavError(f"camera {self.name} read no frame for {STALL_S:g} s: {e}") from e
            colour = frames.get_color_frame()
            if colour:
                self._deliver(np.asanyarray(colour.get_data()).copy())

    def _release(self) -> None:
        self._pipeline.stop()


def _gstreamer(src: str) -> Any:
    cv2 = _import_cv2(src)
    if not re.search(r"GStreamer:\s*YES", cv2.getBuildInformation()):
        raise OrchardNavError(f"camera {src!r} is a GStreamer pipeline, but this OpenCV was built "
                              "without GStreamer (cv2.getBuildInformation() lacks 'GStreamer: YES'); "
                              "use an OpenCV built with it, such as the system's python3-opencv")
    if "appsink" not in src:
        raise OrchardNavError(f"camera {src!r}: a GStreamer pipeline must end in appsink, e.g. "
                              "'... ! videoconvert ! video/x-raw,format=BGR ! appsink drop=true'")
    return _capture(src, src, "CAP_GSTREAMER")


def _network(src: str) -> Any:
    cv2 = _import_cv2(src)
    params: list[int] = []
    # Bound opening and each read, so a dead stream fails instead of blocking the reader.
    for prop, ms in (("CAP_PROP_OPEN_TIMEOUT_MSEC", 5000), ("CAP_PROP_READ_TIMEOUT_MSEC", 1000)):
        if hasattr(cv2, prop):
            params += [getattr(cv2, prop), ms]
    return _capture(src, src, "CAP_FFMPEG", params)


def _v4l2(src: str, device: int | str) -> Any:
    cv2 = _import_cv2(src)
    cap = _capture(src, device, "CAP_V4L2")
    cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not one queued behind others
    return cap


def open_camera(src: str) -> CameraSource:
    """Open the camera ``src`` names (the forms: the module's docstring) and start reading it."""
    if not isinstance(src, str) or not src.strip():
        raise OrchardNavError(f"camera source {src!r} is empty; expected {ACCEPTED}")
    if src.startswith(SCHEME):
        return _StreamCamera(src)
    if src == "realsense" or src.startswith("realsense:"):
        return _RealSenseCamera(src, src.partition(":")[2] or None)
    if " ! " in src:
        return _OpenCVCamera(src, lambda: _gstreamer(src))
    if src.lower().startswith(NETWORK_SCHEMES):
        return _OpenCVCamera(src, lambda: _network(src), open_now=False)
    if src.isdigit():
        return _OpenCVCamera(src, lambda: _v4l2(src, int(src)))
    if re.fullmatch(r"/dev/video\d+", src) or src.startswith("/dev/v4l/"):
        if not Path(src).exists():
            raise OrchardNavError(f"camera {src!r}: no such device; expected {ACCEPTED}")
        return _OpenCVCamera(src, lambda: _v4l2(src, src))
    path = Path(src).expanduser()
    if path.is_file():
        return _OpenCVCamera(src, lambda: _capture(src, str(path), "CAP_ANY"), file=True)
    if "://" in src:
        raise OrchardNavError(f"camera {src!r}: unknown scheme; expected {ACCEPTED}")
    raise OrchardNavError(f"camera {src!r}: no such file or device; expected {ACCEPTED}")


class _Client:
    """One client of a `FrameServer`: the newest frame it has not yet been sent, and the thread
    that sends it. Only that thread closes the socket."""

    def __init__(self, sock: socket.socket, peer: str) -> None:
        self.sock = sock
        self.peer = peer
        self._cond = threading.Condition()
        self._pending: bytearray | None = None
        self._closed = False
        self.thread = threading.Thread(target=self._send_loop, name=f"frame client {peer}", daemon=True)

    @property
    def alive(self) -> bool:
        with self._cond:
            return not self._closed

    def offer(self, msg: bytearray) -> None:
        """Queue ``msg`` (one frame, header and payload) in place of any frame not yet sent."""
        with self._cond:
            self._pending = msg
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify()
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)  # wakes a send in progress

    def _send_loop(self) -> None:
        try:
            while True:
                with self._cond:
                    self._cond.wait_for(lambda: self._pending is not None or self._closed)
                    if self._closed:
                        return
                    msg, self._pending = self._pending, None
                self.sock.sendall(msg)  # the socket's timeout bounds the whole frame
        except OSError as e:
            if self.alive:
                log.info("frame server: dropped client %s: %s", self.peer, e)
        finally:
            self.close()
            self.sock.close()


class FrameServer:
    """Serves frames over TCP to every client that connects (``orchardnav://HOST:PORT``).

    The wire format is in the module's docstring. `send` never waits on a client: one still
    sending an earlier frame skips to the newest, and one that takes over `SEND_TIMEOUT_S` for a
    frame, or whose connection breaks, is dropped.
    """

    def __init__(self, url: str) -> None:
        host, port = parse_stream_url(url)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            self._listener = socket.create_server((host, port), family=family)
        except OSError as e:
            raise OrchardNavError(f"frame server cannot listen on {url}: {e}") from e
        self._listener.settimeout(_POLL_S)
        bound = self._listener.getsockname()[1]
        self._url = f"{SCHEME}{f'[{host}]' if ':' in host else host}:{bound}"
        self._lock = threading.Lock()
        self._clients: list[_Client] = []
        self._index = 0
        self._closed = threading.Event()
        self._acceptor = threading.Thread(target=self._accept, name=f"frame server {self._url}",
                                          daemon=True)
        self._acceptor.start()

    @property
    def url(self) -> str:
        """Where it listens, with the port it bound."""
        return self._url

    @property
    def n_clients(self) -> int:
        """Clients connected now."""
        with self._lock:
            return sum(c.alive for c in self._clients)

    def send(self, frame: np.ndarray, stamp: float) -> None:
        """Send ``frame``, (H, W, 3) uint8 RGB, to every client; ``stamp``: its time on the
        sender's clock, s. Never blocks."""
        if self._closed.is_set():
            raise OrchardNavError(f"frame server {self._url} is closed")
        if not (isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3
                and frame.shape[2] == 3 and 1 <= frame.shape[0] <= MAX_SIDE
                and 1 <= frame.shape[1] <= MAX_SIDE):
            got = f"{frame.shape} {frame.dtype}" if isinstance(frame, np.ndarray) else type(frame).__name__
            raise OrchardNavError(f"frame server {self._url}: a frame must be (H, W, 3) uint8 with "
                                  f"1 <= H, W <= {MAX_SIDE}, got {got}")
        with self._lock:
            index = self._index
            self._index += 1
            self._clients = [c for c in self._clients if c.alive]
            clients = list(self._clients)
        if not clients:
            return
        h, w = frame.shape[:2]
        msg = bytearray(HEADER.size + frame.nbytes)
        HEADER.pack_into(msg, 0, MAGIC, VERSION, h, w, 3, float(stamp), index, frame.nbytes)
        np.frombuffer(msg, np.uint8, offset=HEADER.size).reshape(h, w, 3)[...] = frame
        for c in clients:
            c.offer(msg)

    def close(self) -> None:
        """Stop listening and drop every client; idempotent."""
        if self._closed.is_set():
            return
        self._closed.set()
        with contextlib.suppress(OSError):
            self._listener.shutdown(socket.SHUT_RDWR)  # wakes accept
        self._acceptor.join(_JOIN_S)
        with self._lock:
            clients, self._clients = self._clients, []
        for c in clients:
            c.close()
        for c in clients:
            c.thread.join(_JOIN_S)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _accept(self) -> None:
        try:
            while not self._closed.is_set():
                try:
                    sock, addr = self._listener.accept()
                except TimeoutError:
                    continue
                except OSError as e:  # out of descriptors, say: keep serving those connected
                    if self._closed.is_set():
                        return
                    log.warning("frame server %s: accept failed: %s", self._url, e)
                    self._closed.wait(RETRY_S)
                    continue
                sock.settimeout(SEND_TIMEOUT_S)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                client = _Client(sock, f"{addr[0]}:{addr[1]}")
                with self._lock:
                    if self._closed.is_set():
                        sock.close()
                        return
                    self._clients.append(client)
                client.thread.start()
                log.info("frame server %s: client %s connected", self._url, client.peer)
        finally:
            self._listener.close()
