"""Tests of cdsp.spaces.euclidean: the chart of position primitives and its argument checks."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.spaces.euclidean import EuclideanSpace

SPACE = EuclideanSpace(3)


def test_the_tangent_at_the_goal_is_the_offset_and_back():
    rng = np.random.default_rng(0)
    x, goal = rng.normal(size=(5, 3)), rng.normal(size=3)
    e = SPACE.to_tangent(x, goal)
    np.testing.assert_array_equal(e, x - goal)
    np.testing.assert_allclose(SPACE.from_tangent(e, goal), x, rtol=0, atol=1e-15)


def test_the_field_is_integrated_on_the_state_itself():
    """A position field moves with its goal: the loop's coordinates are the state, its goal the goal."""
    x, goal = np.array([[1.0, 2.0, 3.0]]), np.array([0.5, 0.0, -1.0])
    assert SPACE.to_field(x, goal) is x and SPACE.from_field(x, goal) is x
    assert SPACE.field_goal(goal) is goal


def test_a_push_adds_a_displacement_without_touching_the_input():
    x = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    pushed = SPACE.apply_push(x, np.array([0.0, 0.0, 2.0]))
    np.testing.assert_array_equal(pushed, [[1.0, 0.0, 2.0], [0.0, 1.0, 2.0]])
    np.testing.assert_array_equal(x[:, 2], 0.0)


def test_distance_is_euclidean_per_state():
    np.testing.assert_allclose(SPACE.distance(np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]), np.zeros(3)), [5.0, 0.0])


@pytest.mark.parametrize("value", [np.zeros(3), np.zeros((4, 3)), [0.0, 1.0, 2.0]])
def test_states_of_shape_d_or_n_by_d_pass(value):
    assert SPACE.check_states(value, "x0").shape[-1] == 3


@pytest.mark.parametrize("value, match", [
    (np.zeros(2), r"expected x0 of shape \(3,\) or \(n, 3\)"),
    (np.zeros((2, 2, 3)), r"expected x0 of shape"),
    ([0.0, np.nan, 0.0], "x0 contains NaN or inf"),
    ("abc", "x0 must be numbers"),
])  # fmt: skip
def test_bad_states_raise_parameter_error_naming_the_argument(value, match):
    with pytest.raises(ParameterError, match=match):
        SPACE.check_states(value, "x0")


@pytest.mark.parametrize("check", [SPACE.check_goal, SPACE.check_push])
@pytest.mark.parametrize("value", [np.zeros(2), np.zeros((1, 3)), [np.inf, 0.0, 0.0], [None, 1.0, 2.0]])
def test_a_goal_or_push_is_one_finite_vector(check, value):
    with pytest.raises(ParameterError, match=r"pushes\[4\]"):
        check(value, "pushes[4]")
