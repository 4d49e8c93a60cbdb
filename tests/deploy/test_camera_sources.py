"""Camera sources: the simulator's frame stream end to end, a video file, and bad sources."""

from __future__ import annotations

import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from orchardnav.deploy.camera import FrameServer, open_camera, parse_stream_url
from orchardnav.errors import OrchardNavError

WIRE_HEADER = "<4sHHHBxdQI"
"""The header as the module's docstring documents it, spelt out here to check it."""


def frame(i: int, h: int = 24, w: int = 32) -> np.ndarray:
    return np.random.default_rng(i).integers(0, 256, (h, w, 3), dtype=np.uint8)


def wait_until(cond: Callable[[], bool], timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.002)


def count_of(cam) -> int:
    latest = cam.latest()
    return 0 if latest is None else latest[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def served() -> Iterator[tuple[FrameServer, object]]:
    """A server on a free port and a camera connected to it."""
    with FrameServer("orchardnav://127.0.0.1:0") as server, open_camera(server.url) as cam:
        wait_until(lambda: server.n_clients == 1)
        yield server, cam


def serve_raw(data: bytes) -> tuple[str, socket.socket]:
    """A TCP server that sends ``data`` to its first client and hangs up."""
    listener = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        conn, _ = listener.accept()
        with conn:
            conn.sendall(data)
            time.sleep(0.2)

    threading.Thread(target=serve, daemon=True).start()
    return f"orchardnav://127.0.0.1:{listener.getsockname()[1]}", listener


def test_frames_go_from_server_to_client_byte_for_byte(served):
    server, cam = served
    assert server.url.startswith("orchardnav://127.0.0.1:") and not server.url.endswith(":0")
    assert cam.latest() is None
    arrivals = []
    for i in range(5):
        sent = frame(i, h=20 + i)  # the size may change from frame to frame
        server.send(sent, stamp=100.0 + i)
        if i == 0:
            cam.wait_first(2.0)
        wait_until(lambda i=i: count_of(cam) == i + 1)
        got, t, count = cam.latest()
        assert count == i + 1 and got.dtype == np.uint8 and np.array_equal(got, sent)
        assert not got.flags.writeable
        arrivals.append(t)
    assert all(b > a for a, b in zip(arrivals, arrivals[1:], strict=False))
    assert arrivals[-1] <= time.monotonic()


def test_the_wire_format_is_the_documented_one():
    with FrameServer("orchardnav://127.0.0.1:0") as server:
        host, port = parse_stream_url(server.url)
        with socket.create_connection((host, port), timeout=2.0) as sock:
            wait_until(lambda: server.n_clients == 1)
            sent = frame(7, h=3, w=5)
            server.send(sent, stamp=12.5)
            data = b""
            while len(data) < 32 + sent.nbytes:
                data += sock.recv(4096)
    assert struct.calcsize(WIRE_HEADER) == 32
    assert struct.unpack(WIRE_HEADER, data[:32]) == (b"ONFR", 1, 3, 5, 3, 12.5, 0, 45)
    assert data[32:] == sent.tobytes()


def test_a_client_that_does_not_read_never_blocks_send_and_a_gone_one_is_dropped():
    with FrameServer("orchardnav://127.0.0.1:0") as server:
        host, port = parse_stream_url(server.url)
        stuck = socket.create_connection((host, port))  # connected, never reads
        gone = socket.create_connection((host, port))
        wait_until(lambda: server.n_clients == 2)
        gone.close()
        big = frame(0, h=1000, w=1000)
        start = time.monotonic()
        for i in range(10):
            server.send(big, float(i))
        assert time.monotonic() - start < 1.0

        def gone_is_dropped() -> bool:
            server.send(big, 0.0)  # a send to a closed peer fails, then the server drops it
            return server.n_clients == 1

        wait_until(gone_is_dropped)
        start = time.monotonic()
        server.close()
        assert time.monotonic() - start < 1.0
        stuck.close()


def test_a_client_started_first_connects_once_the_server_comes_up():
    url = f"orchardnav://127.0.0.1:{free_port()}"
    with open_camera(url) as cam:
        time.sleep(0.3)  # refused once or twice
        assert cam.latest() is None and cam.error is None
        with FrameServer(url) as server:
            wait_until(lambda: server.n_clients == 1)
            server.send(frame(0), 0.0)
            cam.wait_first(2.0)
            assert np.array_equal(cam.latest()[0], frame(0))


def test_a_stalled_stream_keeps_its_last_frame_and_the_frame_ages(served):
    server, cam = served
    for i in range(3):
        server.send(frame(i), float(i))
        wait_until(lambda i=i: count_of(cam) == i + 1)
    _, t, _ = cam.latest()
    time.sleep(0.15)
    got, t2, count = cam.latest()
    assert (t2, count) == (t, 3) and np.array_equal(got, frame(2))
    age = time.monotonic() - t
    assert age >= 0.15
    server.close()  # the server going away is a stall too
    time.sleep(0.1)
    got, t3, count = cam.latest()
    assert (t3, count) == (t, 3) and time.monotonic() - t3 > age and cam.error is None


COLOURS_RGB = [(255, 0, 0), (0, 255, 0), (0, 0, 255)]


def test_a_video_file_plays_rgb_at_its_frame_rate_and_holds_its_last_frame(tmp_path: Path):
    cv2 = pytest.importorskip("cv2")
    path, fps, n = tmp_path / "clip.avi", 20.0, 6
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (32, 24))
    assert writer.isOpened()
    for i in range(n):
        rgb = np.full((24, 32, 3), COLOURS_RGB[i % 3], np.uint8)
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()

    with open_camera(str(path)) as cam:
        cam.wait_first(2.0)
        seen: dict[int, tuple[np.ndarray, float]] = {}
        deadline = time.monotonic() + 3.0
        while count_of(cam) < n and time.monotonic() < deadline:
            f, t, count = cam.latest()
            seen.setdefault(count, (f, t))
            time.sleep(0.002)
        f, t, count = cam.latest()
        seen.setdefault(count, (f, t))
        assert max(seen) == n
        for count, (f, _) in seen.items():
            mean = f.reshape(-1, 3).mean(axis=0)
            assert np.all(np.abs(mean - COLOURS_RGB[(count - 1) % 3]) < 40), (count, mean)
        first, last = min(seen), max(seen)
        period = (seen[last][1] - seen[first][1]) / (last - first)
        assert 0.8 / fps < period < 2.5 / fps  # paced, not as fast as it decodes
        time.sleep(0.15)
        _, t_end, count = cam.latest()
        assert count == n and t_end == seen[n][1] and time.monotonic() - t_end > 0.15
        assert cam.error is None
    cam.close()


@pytest.mark.parametrize("url, match", [
    ("tcp://127.0.0.1:5600", "wrong scheme"),
    ("orchardnav://127.0.0.1", "no port"),
    ("orchardnav://127.0.0.1:http", "bad port"),
    ("orchardnav://127.0.0.1:70000", "bad port"),
    ("orchardnav://:5600", "no host"),
    ("orchardnav://127.0.0.1:5600/cam", "more than a host and port"),
])
def test_a_bad_stream_url_says_what_was_expected(url, match):
    for parse in (parse_stream_url, FrameServer):
        with pytest.raises(OrchardNavError, match=f"{match}.*orchardnav://HOST:PORT"):
            parse(url)


@pytest.mark.parametrize("src, match", [
    ("{tmp}/missing.mp4", "missing.mp4'?: no such file"),
    ("/dev/video99", "/dev/video99'?: no such device"),
    ("tcp://127.0.0.1:5600", "unknown scheme"),
    ("orchardnav://127.0.0.1", "no port"),
    ("", "empty"),
])
def test_a_bad_camera_source_names_itself_and_the_accepted_forms(src, match, tmp_path: Path):
    with pytest.raises(OrchardNavError, match=match) as e:
        open_camera(src.format(tmp=tmp_path))
    assert "orchardnav://HOST:PORT" in str(e.value)


@pytest.mark.parametrize("data", [
    b"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\n\r\n<html><body>hello</body></html>\n",
    b"SSH-2.0-OpenSSH_9.6\r\n",  # shorter than a header
])
def test_a_server_that_is_not_a_frame_stream_is_a_clear_error(data):
    url, listener = serve_raw(data)
    with listener, open_camera(url) as cam:
        start = time.monotonic()
        with pytest.raises(OrchardNavError, match="does not send an orchardnav frame stream"):
            cam.wait_first(5.0)
        assert time.monotonic() - start < 2.0  # at once, not after the timeout


def header(version=1, h=2, w=2, channels=3, size=None) -> bytes:
    return struct.pack(WIRE_HEADER, b"ONFR", version, h, w, channels, 0.0, 0,
                       h * w * 3 if size is None else size)


@pytest.mark.parametrize("head, match", [
    (header(version=2), "version 2, expected version 1"),
    (header(channels=4), "4 channels, expected 3"),
    (header(w=5000), "2x5000 frame, expected 1 to 4096"),
    (header(size=7), "payload of 7 bytes"),
])
def test_a_malformed_frame_header_is_a_clear_error(head, match):
    url, listener = serve_raw(head + bytes(12))
    with listener, open_camera(url) as cam, pytest.raises(OrchardNavError, match=match):
        cam.wait_first(5.0)


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 3), np.float32),
                                 np.zeros((4, 4097, 3), np.uint8), [[0, 0, 0]]])
def test_the_server_refuses_a_frame_that_is_not_hw3_uint8(bad):
    with FrameServer("orchardnav://127.0.0.1:0") as server, \
            pytest.raises(OrchardNavError, match=r"must be \(H, W, 3\) uint8"):
        server.send(bad, 0.0)


def test_a_source_that_never_delivers_times_out_in_wait_first(served):
    _, cam = served  # connected; the server sends nothing
    start = time.monotonic()
    with pytest.raises(OrchardNavError, match=r"camera orchardnav://127\.0\.0\.1:\d+ delivered no "
                                              r"frame in 0\.3 s"):
        cam.wait_first(0.3)
    assert 0.25 < time.monotonic() - start < 1.5


def test_a_cv2_device_that_opens_but_never_reads_fails_after_a_second(monkeypatch):
    cv2 = pytest.importorskip("cv2")

    class NeverReads:
        def __init__(self, *args):
            pass

        def isOpened(self):
            return True

        def set(self, *args):
            return True

        def read(self):
            return False, None

        def release(self):
            pass

    monkeypatch.setattr(cv2, "VideoCapture", NeverReads)
    with open_camera("0") as cam:
        start = time.monotonic()
        with pytest.raises(OrchardNavError, match="camera 0 read no frame for 1 s"):
            cam.wait_first(5.0)
        assert time.monotonic() - start < 2.5
        assert "read no frame" in str(cam.error)


def test_a_gstreamer_pipeline_needs_an_opencv_built_with_it():
    cv2 = pytest.importorskip("cv2")
    if "GStreamer:                   YES" in cv2.getBuildInformation():
        pytest.skip("this OpenCV has GStreamer")
    with pytest.raises(OrchardNavError, match="built without GStreamer"):
        open_camera("videotestsrc ! videoconvert ! appsink")


def test_without_opencv_a_file_source_names_the_extra(monkeypatch, tmp_path: Path):
    path = tmp_path / "clip.avi"
    path.write_bytes(b"")
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(OrchardNavError, match=r"pip install 'orchardnav\[deploy\]'"):
        open_camera(str(path))


def test_the_module_imports_without_opencv_or_realsense():
    code = ("import sys; import orchardnav.deploy.camera; "
            "assert not {'cv2', 'pyrealsense2'} & set(sys.modules), sys.modules.keys()")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_close_twice_is_fine():
    server = FrameServer("orchardnav://127.0.0.1:0")
    cam = open_camera(server.url)
    cam.close()
    cam.close()
    server.close()
    server.close()
    with pytest.raises(OrchardNavError, match="closed"):
        server.send(frame(0), 0.0)
    with pytest.raises(OrchardNavError, match="closed before its first frame"):
        cam.wait_first(0.1)
