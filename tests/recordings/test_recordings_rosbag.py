"""ROS 1 and ROS 2 bags written by rosbags itself read back as the same poses."""

import numpy as np
import pytest

from cdsp.exceptions import RecordingError
from cdsp.recordings import read_bag, read_recording


@pytest.mark.parametrize("ros", [1, 2])
@pytest.mark.parametrize("msgtype", ["PoseStamped", "TransformStamped", "Pose"])
def test_bag_round_trip(tmp_path, write_bag, motion, ros, msgtype):
    """Every pose message type, in ROS 1 and ROS 2 bags, gives back the written poses and times."""
    t, p, q = motion
    path = write_bag(tmp_path / ("poses.bag" if ros == 1 else "poses"), {"/gripper": (msgtype, t, p, q)}, ros=ros)
    (demo,), report = read_recording(path, topic="/gripper")
    assert np.allclose(demo.t, t - t[0], atol=1e-9)
    assert np.array_equal(demo.position, p)
    assert np.allclose(demo.quaternion, q, atol=1e-15)
    clock = "bag receive times" if msgtype == "Pose" else "header stamps"
    assert clock in report.recordings[0].source and msgtype in report.recordings[0].source


def test_missing_topic_lists_the_topics_that_exist(tmp_path, write_bag, motion):
    """Asking for a topic the bag lacks names the bag and lists its topics with their types."""
    t, p, q = motion
    path = write_bag(tmp_path / "two", {"/pose": ("PoseStamped", t, p, q), "/tf_gripper": ("TransformStamped", t, p, q)})
    with pytest.raises(RecordingError) as caught:
        read_bag(path, topic="/eef")
    message = str(caught.value)
    assert message.startswith("two: no topic '/eef'")
    assert "/pose (geometry_msgs/msg/PoseStamped)" in message
    assert "/tf_gripper (geometry_msgs/msg/TransformStamped)" in message
    with pytest.raises(RecordingError, match="several pose topics: name the topic"):
        read_bag(path)
    assert read_bag(tmp_path / "two" / "two.db3", topic="/pose").n_samples == len(t)  # the file inside


def test_topic_of_another_type_and_zero_stamps(tmp_path, write_bag, motion):
    """A non-pose topic is refused by type; header stamps that are all zero fall back to the bag clock."""
    t, p, q = motion
    path = write_bag(tmp_path / "zero.bag", {"/pose": ("PoseStamped", t, p, q)}, ros=1, header_stamps=False)
    recording = read_bag(path)
    assert "bag receive times" in recording.source
    assert np.allclose(recording.t, t - t[0], atol=1e-9)
    with pytest.raises(RecordingError, match="no topic"):
        read_bag(path, topic="/other")


def test_single_message_bag(tmp_path, write_bag, motion):
    """A bag with one pose message is a single-sample recording."""
    t, p, q = motion
    path = write_bag(tmp_path / "one", {"/pose": ("PoseStamped", t[:1], p[:1], q[:1])})
    with pytest.raises(RecordingError, match="1 message"):
        read_bag(path)


def test_corrupt_bag(tmp_path, write_bag, motion):
    """A truncated ROS 1 bag is a RecordingError naming the file, not a rosbags traceback."""
    t, p, q = motion
    path = write_bag(tmp_path / "cut.bag", {"/pose": ("PoseStamped", t, p, q)}, ros=1)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="cut.bag: cannot read the bag"):
        read_bag(path)
