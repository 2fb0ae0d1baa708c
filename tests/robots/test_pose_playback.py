"""A pose primitive learned with cdsp.fit_pose from the shipped recordings plugs into playback."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.fields import TaskSpaceField
from robots.playback import GoalChange, Push, play, reach


@pytest.fixture(scope="module")
def pick_and_place(fast_fit):
    demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
    return demos, fit_pose(demos, **fast_fit)


def test_pose_primitive_is_a_task_space_field(pick_and_place):
    """cdsp's PosePrimitive satisfies the TaskSpaceField protocol unchanged."""
    _, primitive = pick_and_place
    assert isinstance(primitive, TaskSpaceField)


@pytest.mark.parametrize("event", ["none", "push", "goal_change"])
def test_pose_playback_converges_within_limits(arm, pick_and_place, event):
    """Playback, a 10 cm push, a goal change: 5 mm / 0.02 rad at the end, limits at every tick."""
    demos, primitive = pick_and_place
    start = reach(arm, demos[0].start_position, demos[0].start_quaternion)
    assert start.converged, start.message
    turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.1]), primitive.goal_quaternion)
    events = {
        "none": [],
        "push": [Push(1.5, gripper_displacement=[0.0, 0.06, 0.08])],
        "goal_change": [GoalChange(1.5, position=primitive.goal_position + [-0.03, -0.04, 0.0], quaternion=turned)],
    }[event]
    report = play(arm, primitive, start.q[-1], events=events)
    assert report.converged, report.message
    assert report.final_position_error < 5e-3 and report.final_orientation_error < 0.02
    assert report.limit_violations(atol=0.0) == []
    assert np.all(np.abs(report.qdot) <= report.limits.velocity)
