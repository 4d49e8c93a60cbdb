"""Import ROS 1 and ROS 2 bags of real flights (MAVROS topics), without ROS.

Each bag becomes one episode. Every camera frame becomes a tick; the other topics are
synchronised to the frame's stamp: pose and body velocity interpolated linearly, the RC
switch and the yaw-rate setpoint held from their last message at or before the stamp.
Frames before every topic has spoken, or after the pose/velocity streams end, are skipped.

State: roll and pitch from the pose's orientation (ENU), body-frame FLU velocity and yaw
rate from ``velocity_body``, height from the pose's z (or a height topic). Command: the
setpoint's ENU yaw rate / 45 °/s (+ turns left). In control: the agent when the RC channel
(7 by default) reads above 1500 µs, else the pilot.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.data import codec as codecs
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.data.staging import imported_sources, same_path, staged
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, MAX_YAW_RATE_DEG, PILOT
from orchardnav.progress import progress_bar
from orchardnav.tick import EncodedFrame, Tick

RCIN_MSG = """\
std_msgs/Header header
uint8 rssi
uint16[] channels
"""
"""``mavros_msgs/RCIn``: raw RC input, µs per channel."""

POSITION_TARGET_MSG = """\
std_msgs/Header header
uint8 coordinate_frame
uint8 FRAME_LOCAL_NED = 1
uint8 FRAME_LOCAL_OFFSET_NED = 7
uint8 FRAME_BODY_NED = 8
uint8 FRAME_BODY_OFFSET_NED = 9
uint16 type_mask
uint16 IGNORE_PX = 1
uint16 IGNORE_PY = 2
uint16 IGNORE_PZ = 4
uint16 IGNORE_VX = 8
uint16 IGNORE_VY = 16
uint16 IGNORE_VZ = 32
uint16 IGNORE_AFX = 64
uint16 IGNORE_AFY = 128
uint16 IGNORE_AFZ = 256
uint16 FORCE = 512
uint16 IGNORE_YAW = 1024
uint16 IGNORE_YAW_RATE = 2048
geometry_msgs/Point position
geometry_msgs/Vector3 velocity
geometry_msgs/Vector3 acceleration_or_force
float32 yaw
float32 yaw_rate
"""
"""``mavros_msgs/PositionTarget``: ``setpoint_raw/local`` (MAVROS converts to ENU/FLU)."""

RCIN = "mavros_msgs/msg/RCIn"
POSITION_TARGET = "mavros_msgs/msg/PositionTarget"


def mavros_typestore(ros2: bool) -> Any:
    """A rosbags typestore (ROS 2 Humble or ROS 1 Noetic) with the MAVROS messages used."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    types: dict = {}
    types.update(get_types_from_msg(RCIN_MSG, RCIN))
    types.update(get_types_from_msg(POSITION_TARGET_MSG, POSITION_TARGET))
    store.register(types)
    return store


@dataclass(frozen=True)
class RosbagTopics:
    """Which topics carry what, and how to read them."""

    image: str = "/d435i/color/image_raw/compressed"
    """Camera: sensor_msgs/CompressedImage (JPEG/PNG) or sensor_msgs/Image."""
    pose: str = "/mavros/local_position/pose"
    """geometry_msgs/PoseStamped, ENU: roll, pitch and (by default) height."""
    velocity: str = "/mavros/local_position/velocity_body"
    """geometry_msgs/TwistStamped in the body FLU frame: vx, vy (m/s), yaw rate (rad/s)."""
    rc: str = "/mavros/rc/in"
    """mavros_msgs/RCIn: the intervention switch."""
    setpoint: str = "/mavros/setpoint_raw/local"
    """mavros_msgs/PositionTarget: the yaw-rate command (rad/s, ENU)."""
    height: str | None = None
    """Height above ground: sensor_msgs/Range or std_msgs/Float64/Float32; None: pose z."""
    rc_channel: int = 7
    """RC channel of the switch, 1-based (the authors': 7)."""
    rc_agent_above_us: int = 1500
    """The agent is in control while the channel reads above this, µs."""
    image_time_offset_s: float = 0.0
    """Added to every camera stamp before synchronising, s (the authors shifted theirs)."""

    def __post_init__(self) -> None:
        if self.rc_channel < 1:
            raise ValueError(f"rc_channel is 1-based, got {self.rc_channel}")
        if not math.isfinite(self.image_time_offset_s):
            raise ValueError(f"image_time_offset_s must be finite, got {self.image_time_offset_s}")


def _stamp(msg: Any, bag_ns: int) -> float:
    header = getattr(msg, "header", None)
    if header is not None:
        st = header.stamp
        t = st.sec + st.nanosec * 1e-9
        if t > 0:
            return t
    return bag_ns * 1e-9


def _roll_pitch(q: Any) -> tuple[float, float]:
    """Roll and pitch of an ENU→FLU orientation quaternion (x, y, z, w), rad."""
    x, y, z, w = q.x, q.y, q.z, q.w
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    return roll, pitch


def _image_array(msg: Any, msgtype: str, what: str) -> tuple[np.ndarray, bytes, str]:
    if msgtype.endswith("CompressedImage"):
        return codecs.decode_any(bytes(msg.data), what)
    h, w, enc = int(msg.height), int(msg.width), str(msg.encoding).lower()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1,
                "8uc3": 3}.get(enc)
    if channels is None:
        raise OrchardNavError(f"{what}: image encoding {msg.encoding!r} not supported "
                              f"(rgb8, bgr8, rgba8, bgra8, mono8)")
    data = np.asarray(msg.data, dtype=np.uint8)
    step = int(msg.step)
    if step < w * channels or data.size < h * step:
        raise OrchardNavError(f"{what}: {data.size} bytes for {w}×{h} {enc} (step {step})")
    img = data[: h * step].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    if channels == 1:
        img = np.repeat(img, 3, axis=2)
    elif enc.startswith("bgr"):
        img = img[..., [2, 1, 0]]
    else:
        img = img[..., :3]
    return np.ascontiguousarray(img), b"", ""


class _Series:
    """Stamps (N,) and values (N, K) of one topic, in stamp order."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.t: list[float] = []
        self.v: list[tuple[float, ...]] = []

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(self.t, np.float64)
        v = np.asarray(self.v, np.float64).reshape(len(self.t), -1)
        order = np.argsort(t, kind="stable")
        return t[order], v[order]


def import_rosbags(
    bags: Sequence[str | Path],
    dst: str | Path,
    topics: RosbagTopics | None = None,
    append: bool = False,
    iteration: int = 0,
    tags: Sequence[str] = (),
    codec: str | None = None,
    progress: bool = True,
) -> int:
    """Import bags (ROS 1 ``.bag`` files, ROS 2 bag folders) as one dataset, a bag an episode.

    Args:
        bags: bag paths.
        dst: the dataset to create (or to add to, with ``append``).
        topics: topic names and reading options (default: the authors' MAVROS topics).
        append: add to an existing dataset.
        iteration: imitation iteration of every bag.
        tags: tags for every imported episode.
        codec: frame codec; default keeps compressed frames as they are (raw ones: JPEG).
        progress: show a progress bar.

    Returns:
        The number of episodes imported. With ``append``, a bag already imported into ``dst``
        is skipped (importing the same bag twice adds it once).

    Raises:
        OrchardNavError: a missing bag or topic, an unreadable frame, a non-finite value;
            ``dst`` is unchanged.
    """
    topics = topics or RosbagTopics()
    paths = [Path(b) for b in bags]
    if not paths:
        raise OrchardNavError("import rosbag: give at least one bag")
    for p in paths:
        if not p.exists():
            raise OrchardNavError(f"{p}: no such bag")
    if append:
        done = imported_sources(dst, "rosbag", lambda e: [(e.meta.config or {}).get("bag", "")])
        kept = [p for p in paths if same_path(p) not in done]
        if len(kept) < len(paths):
            logging.getLogger(__name__).info(
                "%d bag(s) already in %s, skipped", len(paths) - len(kept), dst)
        paths = kept
    with staged(dst, append=append) as tmp, Recorder(tmp, fsync_interval_s=None) as rec:
        for p in paths:
            _import_bag(rec, p, topics, iteration, tuple(tags), codec, progress)
    return len(paths)


def _import_bag(
    rec: Recorder,
    path: Path,
    topics: RosbagTopics,
    iteration: int,
    tags: tuple[str, ...],
    codec: str | None,
    progress: bool,
) -> None:
    from rosbags.highlevel import AnyReader, AnyReaderError

    ros2 = path.is_dir() or path.suffix != ".bag"
    try:
        reader = AnyReader([path], default_typestore=mavros_typestore(ros2))
        reader.open()
    except (AnyReaderError, OSError, ValueError) as exc:
        raise OrchardNavError(f"{path}: not a readable ROS bag ({exc})") from exc
    try:
        _read_bag(rec, reader, path, topics, iteration, tags, codec, progress)
    finally:
        reader.close()


def _read_bag(
    rec: Recorder,
    reader: Any,
    path: Path,
    topics: RosbagTopics,
    iteration: int,
    tags: tuple[str, ...],
    codec: str | None,
    progress: bool,
) -> None:
    from rosbags.highlevel import AnyReaderError

    by_topic: dict[str, list] = {}
    for c in reader.connections:
        by_topic.setdefault(c.topic, []).append(c)
    wanted = {"image": topics.image, "pose": topics.pose, "velocity": topics.velocity,
              "rc": topics.rc, "setpoint": topics.setpoint}
    if topics.height:
        wanted["height"] = topics.height
    for role, topic in wanted.items():
        if topic not in by_topic:
            have = ", ".join(sorted(by_topic)) or "none"
            raise OrchardNavError(f"{path}: {role} topic {topic} not found (topics: {have})")

    series = {role: _Series(topic) for role, topic in wanted.items() if role != "image"}
    conns = [c for role, t in wanted.items() if role != "image" for c in by_topic[t]]
    role_of = {t: r for r, t in wanted.items()}
    ch = topics.rc_channel - 1
    try:
        for conn, bag_ns, raw in reader.messages(connections=conns):
            role = role_of[conn.topic]
            msg = reader.deserialize(raw, conn.msgtype)
            t = _stamp(msg, bag_ns)
            s = series[role]
            if role == "pose":
                roll, pitch = _roll_pitch(msg.pose.orientation)
                vals: tuple[float, ...] = (roll, pitch, msg.pose.position.z)
            elif role == "velocity":
                vals = (msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z)
            elif role == "rc":
                channels = list(msg.channels)
                if len(channels) <= ch:
                    continue  # an RC frame without the switch channel says nothing
                vals = (float(channels[ch]),)
            elif role == "setpoint":
                vals = (float(msg.yaw_rate),)
            else:
                vals = (float(msg.range if hasattr(msg, "range") else msg.data),)
            if not all(math.isfinite(v) for v in vals):
                raise OrchardNavError(
                    f"{path}: {conn.topic} message {len(s.t)} (t={t:.3f} s): non-finite value"
                )
            s.t.append(t)
            s.v.append(vals)
    except AnyReaderError as exc:
        raise OrchardNavError(f"{path}: cannot decode messages ({exc})") from exc
    arrays = {}
    for role, s in series.items():
        if not s.t:
            raise OrchardNavError(f"{path}: {role} topic {s.topic} has no messages")
        arrays[role] = s.arrays()
    start = max(a[0][0] for a in arrays.values())
    stop = min(arrays[r][0][-1] for r in ("pose", "velocity") + (("height",) if topics.height
                                                                 else ()))

    meta = EpisodeMeta(
        source="rosbag", iteration=iteration, tags=tags,
        config={"bag": str(path.absolute()), "topics": {k: v for k, v in wanted.items()},
                "rc_channel": topics.rc_channel, "rc_agent_above_us": topics.rc_agent_above_us,
                "image_time_offset_s": topics.image_time_offset_s},
    )
    img_conns = by_topic[topics.image]
    n_img = sum(c.msgcount for c in img_conns)
    began = False
    skipped = 0
    scale = 1.0 / math.radians(MAX_YAW_RATE_DEG)
    last_t = -math.inf
    shape = None
    for k, (conn, bag_ns, raw) in enumerate(progress_bar(
            reader.messages(connections=img_conns), total=n_img, desc=path.name,
            unit="frame", disable=not progress)):
        what = f"{path}: {conn.topic} message {k}"
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except AnyReaderError as exc:
            raise OrchardNavError(f"{what}: cannot decode ({exc})") from exc
        t = _stamp(msg, bag_ns) + topics.image_time_offset_s
        if t < start or t > stop or t < last_t:
            skipped += 1
            continue
        image, data, fmt = _image_array(msg, conn.msgtype, what)
        if shape is None:
            shape = image.shape
        elif image.shape != shape:
            raise OrchardNavError(f"{what}: frame is {image.shape}, earlier ones {shape}")
        pt, pv = arrays["pose"]
        vt, vv = arrays["velocity"]
        roll, pitch, z = (float(np.interp(t, pt, pv[:, j])) for j in range(3))
        vx, vy, wz = (float(np.interp(t, vt, vv[:, j])) for j in range(3))
        if topics.height:
            ht, hv = arrays["height"]
            z = float(np.interp(t, ht, hv[:, 0]))
        rt, rv = arrays["rc"]
        rc_us = rv[np.searchsorted(rt, t, side="right") - 1, 0]
        st, sv = arrays["setpoint"]
        command = float(sv[np.searchsorted(st, t, side="right") - 1, 0]) * scale
        by = AGENT if rc_us > topics.rc_agent_above_us else PILOT
        if not began:
            rec.begin_episode(meta, codec=codec or fmt or "jpeg")
            began = True
        # The message's compressed bytes when they are already in the episode's codec.
        frame = (EncodedFrame(data, image.shape[0], image.shape[1], fmt)
                 if fmt and fmt == rec.episode_codec else image)
        rec.append(Tick(timestamp=t, image=frame,
                        state=np.array([roll, pitch, vx, vy, wz, z], np.float32),
                        command=command, controlled_by=by,
                        pilot_command=command if by == PILOT else math.nan))
        last_t = t
    if not began:
        raise OrchardNavError(
            f"{path}: none of the {n_img} frames on {topics.image} falls between "
            f"{start:.3f} s and {stop:.3f} s, where every topic has data"
        )
    rec.end_episode(extra={"imported_from": str(path.absolute()), "skipped_frames": skipped})
