"""Import of ROS 1 and ROS 2 bags: topics synchronised to frames, command sign, bad input."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest
from data_helpers import frame
from PIL import Image

from orchardnav.data import FlightDataset
from orchardnav.data.rosbag import POSITION_TARGET, RCIN, RosbagTopics, import_rosbags
from orchardnav.data.rosbag import mavros_typestore as typestore_for
from orchardnav.errors import OrchardNavError

IMAGE_TOPIC = "/d435i/color/image_raw/compressed"
RAW_TOPIC = "/cam/image_raw"
YAW_RATE = math.radians(22.5)  # half the command range, turning left (ENU)
T0 = 1000.0


def _msgs(store, raw_images: bool, drop: str | None):
    """(topic, type, t, message) of a 2 s flight: frames at 10 Hz, states at 50 Hz."""
    T = store.types
    ros1 = "seq" in T["std_msgs/msg/Header"].__dataclass_fields__

    def header(t: float):
        sec = int(t)
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
        extra = {"seq": 0} if ros1 else {}
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="", **extra)
    out = []
    vec = T["geometry_msgs/msg/Vector3"]
    for k in range(101):
        t = T0 + k * 0.02
        roll = 0.1 * (t - T0)  # grows linearly: interpolation is exact
        q = T["geometry_msgs/msg/Quaternion"](x=math.sin(roll / 2), y=0.0, z=0.0,
                                              w=math.cos(roll / 2))
        pose = T["geometry_msgs/msg/PoseStamped"](header=header(t), pose=T[
            "geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](
                x=0.0, y=0.0, z=1.8), orientation=q))
        out.append(("/mavros/local_position/pose", "geometry_msgs/msg/PoseStamped", t, pose))
        twist = T["geometry_msgs/msg/TwistStamped"](header=header(t), twist=T[
            "geometry_msgs/msg/Twist"](linear=vec(x=0.6, y=-0.1, z=0.0),
                                       angular=vec(x=0.0, y=0.0, z=0.3)))
        out.append(("/mavros/local_position/velocity_body", "geometry_msgs/msg/TwistStamped",
                    t, twist))
    for k in range(5):  # the switch: agent for the first second, then the pilot
        t = T0 + k * 0.5
        rc = T[RCIN](header=header(t), rssi=0, channels=np.array(
            [1500] * 6 + [1900 if t < T0 + 1.0 else 1100] + [1500], np.uint16))
        out.append(("/mavros/rc/in", RCIN, t, rc))
    for k in range(21):
        t = T0 + k * 0.1
        sp = T[POSITION_TARGET](
            header=header(t), coordinate_frame=1, type_mask=0,
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0), velocity=vec(
                x=0.0, y=0.0, z=0.0), acceleration_or_force=vec(x=0.0, y=0.0, z=0.0),
            yaw=0.0, yaw_rate=YAW_RATE)
        out.append(("/mavros/setpoint_raw/local", POSITION_TARGET, t, sp))
    for k in range(20):
        t = T0 + 0.05 + k * 0.1
        img = frame(k)
        if raw_images:
            bgr = np.ascontiguousarray(img[..., ::-1])
            msg = T["sensor_msgs/msg/Image"](header=header(t), height=48, width=64,
                                             encoding="bgr8", is_bigendian=0, step=64 * 3,
                                             data=bgr.reshape(-1))
            out.append((RAW_TOPIC, "sensor_msgs/msg/Image", t, msg))
        else:
            buf = io.BytesIO()
            Image.fromarray(img).save(buf, format="PNG")
            msg = T["sensor_msgs/msg/CompressedImage"](
                header=header(t), format="png", data=np.frombuffer(buf.getvalue(), np.uint8))
            out.append((IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", t, msg))
    return [m for m in out if m[0] != drop]


def write_bag(path: Path, ros2: bool, raw_images: bool = False, drop: str | None = None):
    store = typestore_for(ros2)
    msgs = sorted(_msgs(store, raw_images, drop), key=lambda m: m[2])
    if ros2:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=9)
    else:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    with writer:
        conns = {}
        for topic, typ, t, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=store)
            data = store.serialize_cdr(msg, typ) if ros2 else store.serialize_ros1(msg, typ)
            writer.write(conns[topic], int(t * 1e9), data)
    return path


@pytest.mark.parametrize(("ros2", "raw"), [(False, False), (True, True)])
def test_import_bag(tmp_path: Path, ros2: bool, raw: bool) -> None:
    bag = write_bag(tmp_path / ("flight" if ros2 else "flight.bag"), ros2, raw_images=raw)
    topics = RosbagTopics(image=RAW_TOPIC) if raw else RosbagTopics()
    # Raw frames are encoded (JPEG unless told); compressed ones are kept as they are.
    assert import_rosbags([bag], tmp_path / "ds", topics=topics, iteration=1,
                          codec="png" if raw else None, progress=False) == 1
    ds = FlightDataset(tmp_path / "ds")
    (ep,) = ds.episodes
    assert ep.meta.source == "rosbag" and ep.meta.iteration == 1 and ep.complete
    assert ep.n_ticks == 20
    df = ds.ticks()
    t = df["timestamp"].to_numpy()
    np.testing.assert_allclose(t, T0 + 0.05 + 0.1 * np.arange(20), atol=1e-6)
    np.testing.assert_allclose(df["roll"], 0.1 * (t - T0), atol=1e-5)
    np.testing.assert_allclose(df["pitch"], 0.0, atol=1e-6)
    np.testing.assert_allclose(df[["body_vx", "body_vy", "yaw_rate", "height"]],
                               [[0.6, -0.1, 0.3, 1.8]] * 20, atol=1e-6)
    # Setpoint yaw rate +22.5 °/s (ENU, left) is command +0.5.
    np.testing.assert_allclose(df["command"], 0.5, atol=1e-6)
    assert df["controlled_by"].tolist() == ["agent"] * 10 + ["pilot"] * 10
    assert df["pilot_command"].isna().sum() == 10
    np.testing.assert_array_equal(ds.image(0, 4), frame(4))  # lossless, RGB order kept


def test_missing_topic_and_missing_bag(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "f.bag", ros2=False, drop="/mavros/rc/in")
    with pytest.raises(OrchardNavError, match=r"f\.bag: rc topic /mavros/rc/in not found"):
        import_rosbags([bag], tmp_path / "ds", progress=False)
    assert not (tmp_path / "ds").exists()
    with pytest.raises(OrchardNavError, match="no such bag"):
        import_rosbags([tmp_path / "nope.bag"], tmp_path / "ds", progress=False)
    with pytest.raises(OrchardNavError, match="image topic /x not found"):
        import_rosbags([write_bag(tmp_path / "g.bag", ros2=False)], tmp_path / "ds",
                       topics=RosbagTopics(image="/x"), progress=False)
