"""cdsp.spaces.quaternion against scipy's Rotation, and its algebraic properties."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from cdsp.exceptions import CdspError, QuaternionError
from cdsp.spaces import quaternion as quat


def random_quaternions(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


unit_quaternions = arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(
    lambda q: np.linalg.norm(q) > 0.1
).map(lambda q: q / np.linalg.norm(q))


def test_product_matches_scipy_composition():
    p, q = random_quaternions(50, 1), random_quaternions(50, 2)
    expected = (Rotation.from_quat(quat.to_xyzw(p)) * Rotation.from_quat(quat.to_xyzw(q))).as_matrix()
    np.testing.assert_allclose(quat.to_matrix(quat.multiply(p, q)), expected, atol=1e-12)


def test_matrix_conversions_match_scipy():
    q = random_quaternions(200, 3)
    np.testing.assert_allclose(quat.to_matrix(q), Rotation.from_quat(quat.to_xyzw(q)).as_matrix(), atol=1e-12)
    back = quat.from_matrix(quat.to_matrix(q))
    assert np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", back, q)), 1.0, atol=1e-12)


def test_from_matrix_handles_half_turns():
    for axis in np.eye(3):
        r = Rotation.from_rotvec(np.pi * axis).as_matrix()
        q = quat.from_matrix(r)
        np.testing.assert_allclose(quat.to_matrix(q), r, atol=1e-12)


def test_rotation_vector_matches_scipy():
    q = random_quaternions(200, 4)
    expected = Rotation.from_quat(quat.to_xyzw(q)).as_rotvec()
    np.testing.assert_allclose(quat.to_rotation_vector(q), expected, atol=1e-10)
    np.testing.assert_allclose(
        quat.to_matrix(quat.from_rotation_vector(expected)), Rotation.from_rotvec(expected).as_matrix(), atol=1e-12
    )


def test_distance_matches_scipy_magnitude():
    p, q = random_quaternions(100, 5), random_quaternions(100, 6)
    r = Rotation.from_quat(quat.to_xyzw(p)) * Rotation.from_quat(quat.to_xyzw(q)).inv()
    np.testing.assert_allclose(quat.distance(p, q), r.magnitude(), atol=1e-10)
    np.testing.assert_allclose(quat.distance(p, -p), 0.0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions)
def test_exp_log_round_trip_up_to_sign(q):
    if abs(q[0]) < 1e-9:
        return  # a half-turn: log(q) and log(-q) are both valid, of opposite signs
    back = quat.exp(quat.log(q))
    assert abs(abs(np.dot(back, q)) - 1.0) < 1e-12
    np.testing.assert_allclose(quat.log(q), quat.log(-q), atol=1e-12)
    assert np.linalg.norm(quat.log(q)) <= np.pi / 2 + 1e-12


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, 3, elements=st.floats(-0.9, 0.9)))
def test_log_exp_round_trip(v):
    # Inside the shortest-arc ball |v| < pi/2 log inverts exp exactly.
    np.testing.assert_allclose(quat.log(quat.exp(v)), v, atol=1e-10)


def test_small_angles_are_accurate():
    v = np.array([1e-10, -2e-10, 3e-10])
    np.testing.assert_allclose(quat.log(quat.exp(v)), v, rtol=1e-6)
    assert quat.distance(quat.IDENTITY, quat.exp(v)) == pytest.approx(2 * np.linalg.norm(v), rel=1e-6)


def test_make_continuous_removes_sign_flips():
    q = quat.exp(np.linspace(0, 1, 50)[:, None] * np.array([0.3, -0.2, 0.5]))
    flipped = q * np.where(np.arange(50) % 3 == 0, -1.0, 1.0)[:, None]
    fixed = quat.make_continuous(flipped)
    assert np.all(np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) > 0)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", fixed, q)), 1.0)


def test_angular_velocity_and_integrate_are_inverse():
    q0 = random_quaternions(20, 7)
    omega = np.random.default_rng(8).normal(size=(20, 3))
    q1 = quat.integrate(q0, omega, 0.01)
    np.testing.assert_allclose(np.linalg.norm(q1, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(quat.angular_velocity(q0, q1, 0.01), omega, atol=1e-9)
    # World frame: omega dt is the rotation vector of q1 * conj(q0), as scipy composes it.
    r = Rotation.from_quat(quat.to_xyzw(q1)) * Rotation.from_quat(quat.to_xyzw(q0)).inv()
    np.testing.assert_allclose(r.as_rotvec(), omega * 0.01, atol=1e-12)


def test_xyzw_round_trip():
    q = random_quaternions(5)
    np.testing.assert_array_equal(quat.from_xyzw(quat.to_xyzw(q)), q)
    assert quat.to_xyzw([1.0, 0, 0, 0]).tolist() == [0, 0, 0, 1.0]


@pytest.mark.parametrize(
    "bad, match",
    [
        ([1.0, 0, 0], "shape"),
        ([np.nan, 0, 0, 1], "NaN"),
        ([0.0, 0, 0, 0], "zero"),
        ([1.0, 1.0, 0, 0], "not unit"),
        ("abcd", "numeric"),
    ],
)
def test_check_unit_refuses_bad_quaternions(bad, match):
    with pytest.raises(QuaternionError, match=match) as info:
        quat.check_unit(bad)
    assert isinstance(info.value, CdspError)


def test_check_unit_normalises_on_request():
    q = quat.check_unit([2.0, 0, 0, 0], normalize=True)
    np.testing.assert_array_equal(q, [1.0, 0, 0, 0])
    with pytest.raises(QuaternionError, match="row 1"):
        quat.check_unit([[1.0, 0, 0, 0], [0.5, 0, 0, 0]])


def test_make_continuous_handles_sequences_side_by_side():
    q = quat.exp(np.linspace(0, 1, 30)[:, None, None] * np.array([[0.3, -0.2, 0.5], [0.1, 0.4, -0.2]]))
    flipped = q * np.where(np.arange(30) % 4 == 1, -1.0, 1.0)[:, None, None]
    fixed = quat.make_continuous(flipped)
    assert fixed.shape == (30, 2, 4)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=-1) > 0)
    for j in range(2):
        np.testing.assert_array_equal(fixed[:, j], quat.make_continuous(flipped[:, j]))
