"""Tests of cdsp.spaces.unit_quaternion: the chart at a goal orientation and its argument checks."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdsp.exceptions import ParameterError
from cdsp.spaces import quaternion as quat
from cdsp.spaces.unit_quaternion import ORIGIN, UnitQuaternionSpace

SPACE = UnitQuaternionSpace()


def random_quaternions(n, seed):
    return quat.from_xyzw(Rotation.random(n, random_state=seed).as_quat())


def test_from_tangent_inverts_to_tangent_up_to_sign():
    q, goal = random_quaternions(50, 1), random_quaternions(1, 2)[0]
    e = SPACE.to_tangent(q, goal)
    assert e.shape == (50, 3) and np.all(np.linalg.norm(e, axis=1) <= np.pi + 1e-12)  # the shortest arc
    back = SPACE.from_tangent(e, goal)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)


def test_the_tangent_is_the_rotation_from_the_goal_in_the_goal_frame():
    goal = random_quaternions(1, 3)[0]
    turn = np.array([0.2, -0.1, 0.3])
    q = quat.multiply(goal, quat.from_rotation_vector(turn))
    np.testing.assert_allclose(SPACE.to_tangent(q, goal), turn, atol=1e-12)
    assert SPACE.field_goal(goal) is ORIGIN and not ORIGIN.flags.writeable


def test_a_push_turns_the_orientation_in_the_world_frame():
    q = random_quaternions(4, 4)
    push = np.array([0.0, 0.0, 0.5])
    expected = (Rotation.from_rotvec(push) * Rotation.from_quat(quat.to_xyzw(q))).as_quat()
    got = quat.to_xyzw(SPACE.apply_push(q, push))
    np.testing.assert_allclose(np.abs(np.sum(got * expected, axis=1)), 1.0, atol=1e-12)


def test_distance_is_the_angle_to_the_goal():
    goal = random_quaternions(1, 5)[0]
    q = quat.multiply(goal, quat.from_rotation_vector([[0.3, 0.0, 0.0], [0.0, -0.2, 0.0]]))
    np.testing.assert_allclose(SPACE.distance(q, goal), [0.3, 0.2], atol=1e-12)
    np.testing.assert_allclose(SPACE.distance(-q, goal), [0.3, 0.2], atol=1e-12)  # q and -q: one rotation


@pytest.mark.parametrize("value, match", [
    ([0.9, 0.1, 0.0, 0.0], "q0 is not unit"),
    ([np.nan, 0.0, 0.0, 1.0], "q0 contains NaN"),
    ([1.0, 0.0, 0.0], r"shape \(\.\.\., 4\)"),
    (np.tile(quat.IDENTITY, (2, 2, 1)), r"expected q0 of shape \(4,\) or \(n, 4\)"),
    ("wxyz", "numeric"),
])  # fmt: skip
def test_bad_states_raise_parameter_error(value, match):
    with pytest.raises(ParameterError, match=match):
        SPACE.check_states(value, "q0")


def test_a_goal_is_one_unit_quaternion():
    np.testing.assert_array_equal(SPACE.check_goal(quat.IDENTITY, "goal"), quat.IDENTITY)
    with pytest.raises(ParameterError, match=r"goal_changes\[2\] must be one quaternion of shape \(4,\)"):
        SPACE.check_goal(np.tile(quat.IDENTITY, (2, 1)), "goal_changes[2]")
    with pytest.raises(ParameterError, match=r"goal_changes\[2\] is not unit"):
        SPACE.check_goal([2.0, 0.0, 0.0, 0.0], "goal_changes[2]")


@pytest.mark.parametrize("value", [[0.1, 0.0], [np.inf, 0.0, 0.0], np.zeros((1, 3)), "xyz"])
def test_a_push_is_one_finite_rotation_vector(value):
    with pytest.raises(ParameterError, match=r"pushes\[7\]"):
        SPACE.check_push(value, "pushes[7]")
