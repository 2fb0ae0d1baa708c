"""The synthetic recordings: made on the simulated arm, shipped, read by cdsp.recordings."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.spaces import quaternion as quat
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.synthetic_tasks import TASKS, record_task


def test_recorder_makes_varied_demonstrations_with_a_common_goal():
    """Two recordings of a task differ along the way (perturbed, noisy) and end at the task goal."""
    data = record_task("pick_and_place", n_demos=2, n_samples=80, seed=3)
    assert data.shape == (2, 80, 8)
    np.testing.assert_allclose(np.linalg.norm(data[..., 4:], axis=-1), 1.0, atol=1e-9)
    np.testing.assert_allclose(data[0, -1, 1:4], data[1, -1, 1:4])
    np.testing.assert_allclose(data[0, -1, 1:4], TASKS["pick_and_place"].positions[-1])
    assert np.linalg.norm(data[0, 0, 1:4] - data[1, 0, 1:4]) > 5e-3
    assert data[0, -1, 0] != data[1, -1, 0]  # their own durations


def test_speed_profile_is_bell_shaped():
    """Speed starts and ends near zero and peaks mid-motion (minimum-jerk timing)."""
    data = record_task("pour", n_demos=1, n_samples=200, seed=1)[0]
    speed = np.linalg.norm(np.diff(data[:, 1:4], axis=0), axis=1) / np.diff(data[:, 0])
    peak = int(np.argmax(speed))
    assert 0.2 * len(speed) < peak < 0.8 * len(speed)
    assert speed[:3].mean() < 0.3 * speed.max() and speed[-10:].mean() < 0.1 * speed.max()


@pytest.mark.parametrize("task", sorted(TASKS))
def test_shipped_recordings_read_as_pose_demonstrations(task):
    """Each shipped file reads through cdsp.recordings into pose demonstrations with one goal."""
    demos = read_demonstrations(DATA_DIR / f"{task}.npy", None, 10.0)
    assert len(demos) == 6
    goal = demos[0].goal_quaternion
    for demo in demos:
        np.testing.assert_allclose(demo.goal_position, demos[0].goal_position)
        assert quat.distance(demo.goal_quaternion, goal) < 1e-9
        assert 3.0 < demo.duration < 8.0
    assert (DATA_DIR / f"{task}.npy").stat().st_size < 200_000
