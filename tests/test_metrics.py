"""Metrics match the definitions of docs/benchmarks.md#metrics on hand-checkable cases."""

import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cdsp.exceptions import MetricInputError
from cdsp.metrics import (
    dtw_distance,
    final_distance,
    orientation_path_error,
    swept_error_area,
    velocity_rmse,
)
from cdsp.spaces import quaternion as quat

coordinates = st.floats(-100.0, 100.0, allow_nan=False)


def trajectories(n_min=2, n_max=30, d=2):
    return st.integers(n_min, n_max).flatmap(
        lambda n: arrays(np.float64, (n, d), elements=coordinates)
    )


def rotation_3d(angles):
    """A rotation matrix from three Euler angles [rad]."""
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def brute_force_dtw(a, b):
    """Plain DTW: sum of Euclidean costs along the cheapest monotone path, ends matched."""
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    g = np.full((len(a) + 1, len(b) + 1), np.inf)
    g[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            g[i, j] = cost[i - 1, j - 1] + min(g[i - 1, j - 1], g[i - 1, j], g[i, j - 1])
    return g[-1, -1]


# --- swept error area ---------------------------------------------------------------------


@given(trajectories(d=2) | trajectories(d=3))
def test_sea_of_identical_curves_is_zero(x):
    """A reproduction that retraces the demonstration sweeps no area."""
    assert swept_error_area(x, x) == 0.0


def test_sea_of_parallel_segments_is_the_rectangle():
    """Two parallel segments of length 6 at distance 2.5 sweep the 6 x 2.5 rectangle."""
    d = np.stack([np.linspace(0.0, 6.0, 13), np.zeros(13)], axis=1)
    r = d + [0.0, 2.5]
    assert swept_error_area(d, r) == pytest.approx(15.0)


def test_sea_of_one_trapezoid():
    """One quadrilateral (0,0), (2,0), (2,3), (0,1) has the trapezoid's area 4."""
    d = np.array([[0.0, 0.0], [2.0, 0.0]])
    r = np.array([[0.0, 1.0], [2.0, 3.0]])
    assert swept_error_area(d, r) == pytest.approx(4.0)


def test_sea_of_a_crossing_quadrilateral_uses_the_shoelace_formula():
    """A bow-tie quadrilateral's lobes cancel in the shoelace area, as docs/benchmarks.md#metrics defines."""
    d = np.array([[0.0, 0.0], [2.0, 0.0]])
    r = np.array([[2.0, 1.0], [0.0, 1.0]])  # (0,0), (2,0), (0,1), (2,1): two opposite lobes
    assert swept_error_area(d, r) == pytest.approx(0.0)


def test_sea_3d_of_a_unit_square():
    """In 3-D, a unit square in the x-z plane splits into two triangles of area 1/2."""
    d = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    r = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    assert swept_error_area(d, r) == pytest.approx(1.0)


@given(
    steps=arrays(np.float64, st.integers(1, 30), elements=st.floats(0.01, 10.0)),
    data=st.data(),
    angles=arrays(np.float64, 3, elements=st.floats(-np.pi, np.pi)),
    offset=arrays(np.float64, 3, elements=coordinates),
)
def test_sea_3d_of_a_planar_case_equals_2d(steps, data, angles, offset):
    """Planar curves rotated into 3-D sweep the 2-D area, which here is a sum of trapezoids."""
    n = len(steps) + 1
    x = np.concatenate([[0.0], np.cumsum(steps)])
    y = data.draw(arrays(np.float64, n, elements=st.floats(-50.0, 50.0)))
    gap = data.draw(arrays(np.float64, n, elements=st.floats(0.01, 20.0)))
    d2 = np.stack([x, y], axis=1)
    r2 = np.stack([x, y + gap], axis=1)
    area = swept_error_area(d2, r2)
    assert area == pytest.approx(np.sum(0.5 * (gap[:-1] + gap[1:]) * steps))

    rotation = rotation_3d(angles)
    d3 = np.pad(d2, ((0, 0), (0, 1))) @ rotation.T + offset
    r3 = np.pad(r2, ((0, 0), (0, 1))) @ rotation.T + offset
    assert swept_error_area(d3, r3) == pytest.approx(area, rel=1e-9, abs=1e-9)


@given(
    curves=st.integers(2, 30).flatmap(
        lambda n: st.tuples(*[arrays(np.float64, (n, 2), elements=coordinates)] * 2)
    ),
    angle=st.floats(-np.pi, np.pi),
    offset=arrays(np.float64, 2, elements=coordinates),
)
def test_sea_2d_is_rigid_invariant_and_symmetric(curves, angle, offset):
    """The 2-D area is unchanged by rotating and translating both curves, or swapping them."""
    d, r = curves
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    area = swept_error_area(d, r)
    moved = swept_error_area(d @ rotation.T + offset, r @ rotation.T + offset)
    assert moved == pytest.approx(area, rel=1e-9, abs=1e-6)
    assert swept_error_area(r, d) == pytest.approx(area, rel=1e-12, abs=1e-9)


# --- velocity RMSE ------------------------------------------------------------------------


def test_velocity_rmse_by_hand():
    """Squared errors 1 and 4 (summed over coordinates) average to 2.5."""
    v_pred = np.array([[1.0, 0.0], [0.0, 0.0]])
    v_true = np.array([[0.0, 0.0], [0.0, 2.0]])
    assert velocity_rmse(v_pred, v_true) == pytest.approx(np.sqrt(2.5))


@given(trajectories(n_min=1, d=3))
def test_velocity_rmse_of_identical_is_zero(v):
    """A perfect prediction has zero error."""
    assert velocity_rmse(v, v) == 0.0


# --- DTW distance -------------------------------------------------------------------------


@given(trajectories(n_max=60))
def test_dtw_of_identical_is_zero(x):
    """A trajectory is at DTW distance 0 from itself."""
    assert dtw_distance(x, x) == 0.0


def test_dtw_of_a_perpendicular_shift_sums_the_shift():
    """A line shifted by h across itself is h from its twin at each of the 100 kept samples."""
    a = np.stack([np.linspace(0.0, 99.9, 1000), np.zeros(1000)], axis=1)
    b = a + [0.0, 3.0]
    assert dtw_distance(a, b) == pytest.approx(100 * 3.0)


def test_dtw_by_hand_with_different_lengths():
    """(0,0),(1,0),(2,0) against (0,0),(2,0): the middle point costs 1, the ends match."""
    a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    b = np.array([[0.0, 0.0], [2.0, 0.0]])
    assert dtw_distance(a, b, step=1) == pytest.approx(1.0)


@given(
    a=trajectories(n_min=1, n_max=12, d=3),
    b=trajectories(n_min=1, n_max=12, d=3),
)
def test_dtw_is_the_plain_sum_along_the_cheapest_path(a, b):
    """The distance equals a brute-force DTW with unit weights on every step."""
    assert dtw_distance(a, b, step=1) == pytest.approx(brute_force_dtw(a, b), rel=1e-9, abs=1e-9)


def test_dtw_keeps_every_step_th_sample():
    """step=10 compares samples 0, 10, 20, ... of both trajectories."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(95, 2)), rng.normal(size=(61, 2))
    assert dtw_distance(a, b) == pytest.approx(brute_force_dtw(a[::10], b[::10]))
    assert dtw_distance(a, b, step=7) == pytest.approx(brute_force_dtw(a[::7], b[::7]))


# --- final distance -----------------------------------------------------------------------


def test_final_distance_uses_the_last_sample():
    """The last row of a trajectory is 5 from the goal (3-4-5)."""
    x = np.array([[100.0, 100.0], [4.0, 6.0]])
    assert final_distance(x, np.array([1.0, 2.0])) == pytest.approx(5.0)


def test_final_distance_of_one_point():
    """A single position (d,) is measured directly."""
    assert final_distance(np.array([0.0, 3.0, 4.0]), np.zeros(3)) == pytest.approx(5.0)


def _turn(angles, axis=(0.0, 0.0, 1.0)):
    return quat.from_rotation_vector(np.outer(angles, axis))


def test_orientation_path_error_ignores_timing_but_not_the_path():
    """The same turn on another time law has (almost) no path error, unlike the time-aligned error."""
    tau = np.linspace(0.0, 1.0, 200)
    uniform, late = _turn(tau), _turn(tau**3)
    assert orientation_path_error(uniform, late) < 0.01
    assert np.mean(quat.distance(uniform, late)) > 0.2
    tilted = quat.multiply(quat.from_rotation_vector([0.1, 0.0, 0.0]), late)
    assert orientation_path_error(uniform, tilted) == pytest.approx(0.1, abs=0.01)


def test_orientation_path_error_is_symmetric_and_allows_different_lengths():
    a, b = _turn(np.linspace(0.0, 1.0, 50)), _turn(np.linspace(0.0, 0.8, 80) ** 2, axis=(0.6, 0.0, 0.8))
    assert orientation_path_error(a, b) == pytest.approx(orientation_path_error(b, a))
    assert orientation_path_error(a, -a) == 0.0  # q and -q are the same rotation
    assert orientation_path_error(a, b, step=5) == pytest.approx(orientation_path_error(a[::5], b[::5]))
    with pytest.raises(MetricInputError, match="step"):
        orientation_path_error(a, b, step=0)


def test_orientation_path_error_refuses_non_unit_quaternions():
    with pytest.raises(MetricInputError, match="q_b") as info:
        orientation_path_error(_turn([0.0, 0.5]), 2.0 * _turn([0.0, 0.5]))
    assert info.value.argument == "q_b"
    with pytest.raises(MetricInputError, match=r"d in \(4,\)"):
        orientation_path_error(np.zeros((3, 3)), _turn([0.0]))


# --- input errors -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "message", "argument"),
    [
        (lambda: swept_error_area(np.zeros(5), np.zeros(5)),
         "expected demo_x of shape (n, d) with n >= 1, got (5,)", "demo_x"),
        (lambda: swept_error_area(np.zeros((5, 4)), np.zeros((5, 4))),
         "expected demo_x of shape (n, d) with d in (2, 3), got (5, 4)", "demo_x"),
        (lambda: swept_error_area(np.zeros((5, 2)), np.zeros((4, 2))),
         "expected repro_x of shape (5, 2) like demo_x, got (4, 2)", "repro_x"),
        (lambda: swept_error_area(np.zeros((1, 2)), np.zeros((1, 2))),
         "expected at least 2 samples for an area, got 1", "demo_x"),
        (lambda: swept_error_area(np.zeros((5, 2)), np.full((5, 2), np.nan)),
         "repro_x contains NaN at sample 0", "repro_x"),
        (lambda: velocity_rmse(np.zeros((5, 2)), np.zeros((5, 3))),
         "expected v_true of shape (5, 2) like v_pred, got (5, 3)", "v_true"),
        (lambda: velocity_rmse(np.zeros((0, 2)), np.zeros((0, 2))),
         "expected v_pred of shape (n, d) with n >= 1, got (0, 2)", "v_pred"),
        (lambda: dtw_distance(np.zeros((5, 2)), np.zeros((7, 3))),
         "expected b of shape (m, 2) like a (5, 2), got (7, 3)", "b"),
        (lambda: dtw_distance(np.zeros((5, 2)), np.vstack([np.zeros((3, 2)), [[np.inf, 0.0]]])),
         "b contains inf at sample 3", "b"),
        (lambda: dtw_distance(np.zeros((5, 2)), np.zeros((5, 2)), step=0),
         "expected step to be an integer >= 1, got 0", "step"),
        (lambda: dtw_distance(np.zeros((5, 2)), np.zeros((5, 2)), step=2.5),
         "expected step to be an integer >= 1, got 2.5", "step"),
        (lambda: final_distance(np.zeros((5, 2)), np.zeros((1, 2))),
         "expected goal of shape (d,), got (1, 2)", "goal"),
        (lambda: final_distance(np.zeros((5, 3)), np.zeros(2)),
         "expected x of shape (n, 2) or (2,) like goal, got (5, 3)", "x"),
        (lambda: final_distance(np.zeros(2), [np.nan, 0.0]),
         "goal contains NaN at entry 0", "goal"),
        (lambda: velocity_rmse([["a", "b"]], [[0.0, 0.0]]),
         "v_pred must be numeric", "v_pred"),
    ],
)  # fmt: skip
def test_input_errors_say_expected_and_got(call, message, argument):
    """Bad inputs raise MetricInputError naming the argument, what was expected and what came."""
    with pytest.raises(MetricInputError, match=re.escape(message)) as info:
        call()
    assert info.value.argument == argument
