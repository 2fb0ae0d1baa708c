"""Fixtures of the recording tests: a smooth pose motion, and writers of CSV files and ROS bags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cdsp.spaces import quaternion as quat

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data" / "robottasks"


def pose_motion(n: int = 60, duration: float = 2.0, offset=(0.0, 0.0, 0.0)):
    """t (n,), positions (n, 3) [m] and unit quaternions (n, 4) wxyz of a smooth reach that ends at rest."""
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)  # 0 -> 1, at rest at both ends
    start, goal = np.array([0.4, -0.3, 0.2]), np.array([0.6, 0.1, 0.35]) + np.asarray(offset)
    position = start + s[:, None] * (goal - start)
    axis = np.array([0.2, 0.3, 0.9]) / np.linalg.norm([0.2, 0.3, 0.9])
    q = quat.multiply(quat.from_rotation_vector((1.0 - s)[:, None] * 0.8 * axis), np.array([0.5, 0.5, 0.5, 0.5]))
    return t, position, q


@pytest.fixture
def make_motion():
    """The function :func:`pose_motion`, for tests that need several motions."""
    return pose_motion


@pytest.fixture
def motion():
    """A pose motion: (t, position, quaternion)."""
    return pose_motion()


@pytest.fixture
def write_bag():
    """Return ``write(path, messages_by_topic, ros=1|2)``: a bag written by rosbags itself.

    ``messages_by_topic`` maps topic -> (msgtype short name, t (n,), position (n, 3), q (n, 4) wxyz).
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    def write(path, topics, ros=2, header_stamps=True):
        store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        types = store.types
        writer = Writer1(path) if ros == 1 else Writer2(path, version=9)
        with writer:
            for topic, (short, t, position, q) in topics.items():
                msgtype = f"geometry_msgs/msg/{short}"
                connection = writer.add_connection(topic, msgtype, typestore=store)
                for i, (ti, p, qi) in enumerate(zip(t, position, q)):
                    ns = int(round(1e9 * (100.0 + ti)))
                    stamp_ns = ns if header_stamps else 0
                    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
                    header_type = types["std_msgs/msg/Header"]
                    extra = {"seq": i} if "seq" in header_type.__dataclass_fields__ else {}
                    header = header_type(stamp=stamp, frame_id="base", **extra)
                    point = types["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2])
                    vector = types["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2])
                    rotation = types["geometry_msgs/msg/Quaternion"](x=qi[1], y=qi[2], z=qi[3], w=qi[0])
                    pose = types["geometry_msgs/msg/Pose"](position=point, orientation=rotation)
                    if short == "PoseStamped":
                        message = types[msgtype](header=header, pose=pose)
                    elif short == "TransformStamped":
                        transform = types["geometry_msgs/msg/Transform"](translation=vector, rotation=rotation)
                        message = types[msgtype](header=header, child_frame_id="gripper", transform=transform)
                    elif short == "Pose":
                        message = pose
                    else:
                        message = types[msgtype](data=float(ti))
                    raw = store.serialize_ros1(message, msgtype) if ros == 1 else store.serialize_cdr(message, msgtype)
                    writer.write(connection, ns, raw)
        return Path(path)

    return write
