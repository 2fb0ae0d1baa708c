"""Read pose recordings from ROS 1 (``.bag``) and ROS 2 (folder or ``.db3`` / ``.mcap``) bags.

Uses the pure-Python `rosbags <https://gitlab.com/ternaris/rosbags>`_ package: no ROS
installation is needed. One topic is read, of type ``geometry_msgs/PoseStamped``,
``geometry_msgs/TransformStamped`` or ``geometry_msgs/Pose``. ROS stores quaternions
``(x, y, z, w)`` by field name, so no order has to be declared. Time is the message header's
stamp when the type has one (``clock="header"``) or the bag's receive time (``clock="bag"``,
the only choice for plain ``Pose``); the default ``"auto"`` takes the header stamps unless
they are all zero (a recorder that never set them).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdsp._extras import require
from cdsp.exceptions import RecordingError
from cdsp.recordings.file_checks import require_bag_folder, require_regular_file
from cdsp.recordings.recording import Recording

#: Message types read, with how to reach the position and orientation in each.
POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": ("pose", "position", "orientation"),
    "geometry_msgs/msg/TransformStamped": ("transform", "translation", "rotation"),
    "geometry_msgs/msg/Pose": ("", "position", "orientation"),
}

CLOCKS = ("auto", "header", "bag")


def is_bag(path: Path) -> bool:
    """Whether ``path`` looks like a ROS bag: a ``.bag`` file, a ``.db3`` / ``.mcap`` file, or a
    folder holding ``metadata.yaml``."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix.lower() in (".bag", ".db3", ".mcap")


def read_bag(path: str | Path, *, topic: str | None = None, clock: str = "auto") -> Recording:
    """Read the poses published on one topic of a ROS 1 or ROS 2 bag.

    Args:
        path: a ROS 1 ``.bag`` file, a ROS 2 bag folder, or the ``.db3`` / ``.mcap`` file
            inside one (its folder is read).
        topic: the topic to read; may be omitted when exactly one topic has a pose type.
        clock: ``"auto"``, ``"header"`` (message stamps) or ``"bag"`` (receive times).

    Returns:
        The raw recording: positions in the message's units (metres in ROS), quaternions
        converted to cdsp's ``(w, x, y, z)``.

    Raises:
        RecordingError: unreadable or corrupt bag, a missing topic (the message lists the
            topics that exist, with their types), a topic of another type, an unknown clock,
            header stamps requested on ``Pose``, fewer than 2 messages.
        MissingExtraError: rosbags (the ``recordings`` extra) is not installed.
    """
    # Only bags need rosbags: it comes with the recordings extra, not the learning core.
    highlevel = require("rosbags.highlevel", "recordings", "reading ROS bags")
    typesys = require("rosbags.typesys", "recordings", "reading ROS bags")

    path = Path(path)
    label = path.name

    def fail(problem: str) -> RecordingError:
        return RecordingError(f"{label}: {problem}", path=path)

    if clock not in CLOCKS:
        raise fail(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
    bag_path = path.parent if path.is_file() and path.suffix.lower() in (".db3", ".mcap") else path
    if not bag_path.exists():
        raise fail("no such bag")
    if bag_path.is_dir():  # FIFOs and devices would block the reader forever: refused unopened
        require_bag_folder(bag_path, label)
    else:
        require_regular_file(bag_path, label)
    stamps: list[int] = []
    receive: list[int] = []
    values: list[list[float]] = []
    # rosbags raises a variety of errors on corrupt input (its own, struct, KeyError, ...):
    # all of them mean "this is not a readable bag" to the user.
    try:
        with highlevel.AnyReader([bag_path], default_typestore=typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)) as reader:
            topics = {name: info.msgtype for name, info in reader.topics.items()}
            topic, msgtype = _choose_topic(topics, topic, fail)
            member, position_field, orientation_field = POSE_TYPES[msgtype]
            stamped = msgtype != "geometry_msgs/msg/Pose"
            if clock == "header" and not stamped:
                raise fail(f"topic {topic} ({msgtype}) has no header stamps: use the bag clock")
            connections = [c for c in reader.connections if c.topic == topic]
            for connection, timestamp, rawdata in reader.messages(connections=connections):
                message = reader.deserialize(rawdata, connection.msgtype)
                pose = getattr(message, member) if member else message
                p = getattr(pose, position_field)
                q = getattr(pose, orientation_field)
                values.append([p.x, p.y, p.z, q.w, q.x, q.y, q.z])
                receive.append(int(timestamp))
                if stamped:
                    stamps.append(int(message.header.stamp.sec) * 1_000_000_000 + int(message.header.stamp.nanosec))
    except RecordingError:
        raise
    except Exception as exc:  # noqa: BLE001 - see the comment above the try
        raise fail(f"cannot read the bag: {type(exc).__name__}: {exc}") from None
    if len(values) < 2:
        raise fail(f"topic {topic} holds {len(values)} message(s): a demonstration needs at least 2")
    use_header = stamped and (clock == "header" or (clock == "auto" and any(stamps)))
    nanoseconds = np.array(stamps if use_header else receive, dtype=np.int64)
    t = (nanoseconds - nanoseconds[0]) * 1e-9  # relative: float64 keeps ns resolution
    table = np.array(values, dtype=np.float64)
    source = f"bag topic {topic} ({msgtype}), {'header stamps' if use_header else 'bag receive times'}"
    return Recording(path=path, label=label, t=t, position=table[:, :3], quaternion=table[:, 3:], source=source)


def _choose_topic(topics: dict[str, str], topic: str | None, fail: Any) -> tuple[str, str]:
    listing = ", ".join(f"{name} ({msgtype})" for name, msgtype in sorted(topics.items())) or "none"
    if topic is None:
        poses = [name for name, msgtype in topics.items() if msgtype in POSE_TYPES]
        if len(poses) != 1:
            raise fail(
                f"{'no' if not poses else 'several'} pose topics: name the topic to read; "
                f"the bag has {listing}"
            )
        topic = poses[0]
    if topic not in topics:
        raise fail(f"no topic {topic!r} in the bag; it has {listing}")
    if topics[topic] not in POSE_TYPES:
        raise fail(
            f"topic {topic} is {topics[topic]}, expected one of "
            f"{', '.join(sorted(POSE_TYPES))}"
        )
    return topic, topics[topic]
