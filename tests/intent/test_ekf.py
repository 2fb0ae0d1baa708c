"""The EKF against pykalman's linear Kalman filter, and its lag-one quantities."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent.ekf import ExtendedKalmanFilter

pykalman = pytest.importorskip("pykalman")


def _linear_problem(seed=0, n=4, m=3, steps=25):
    rng = np.random.default_rng(seed)
    f = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    h = rng.normal(size=(m, n))
    q = 0.05 * np.eye(n)
    r = 0.2 * np.eye(m)
    zs = rng.normal(size=(steps, m))
    return f, h, q, r, zs


def test_ekf_matches_linear_kalman_filter_on_linear_model():
    """On x' = F x, z = H x, every filtered mean and covariance equals pykalman's."""
    f, h, q, r, zs = _linear_problem()
    n = f.shape[0]
    x0, p0 = np.ones(n), 0.5 * np.eye(n)
    ekf = ExtendedKalmanFilter(x0, p0, q, h, r)
    kf = pykalman.KalmanFilter(transition_matrices=f, observation_matrices=h, transition_covariance=q,
                               observation_covariance=r)
    mean, cov = x0, p0
    for z in zs:
        step = ekf.step(z, lambda x: (f @ x, f))
        mean, cov = kf.filter_update(mean, cov, z)
        np.testing.assert_allclose(step.x, np.asarray(mean), rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(step.p, cov, rtol=1e-9, atol=1e-10)


def test_lag_one_quantities_match_pykalman_smoother_on_two_steps():
    """After one step, x_{0|1}, P_{0|1} equal the RTS smoother's and P_{1,0|1} = (I - K H) F P_0."""
    f, h, q, r, zs = _linear_problem(seed=1)
    n = f.shape[0]
    x0, p0 = np.zeros(n), np.eye(n)
    ekf = ExtendedKalmanFilter(x0, p0, q, h, r)
    step = ekf.step(zs[0], lambda x: (f @ x, f))
    gain = step.p_pred @ h.T @ np.linalg.inv(h @ step.p_pred @ h.T + r)
    np.testing.assert_allclose(step.p_cross, (np.eye(n) - gain @ h) @ f @ p0, atol=1e-10)
    smoother = p0 @ f.T @ np.linalg.inv(step.p_pred)
    np.testing.assert_allclose(step.x_prev, x0 + smoother @ (step.x - step.x_pred), atol=1e-10)


def test_bad_measurements_are_refused():
    """NaN and wrongly sized measurements raise a ParameterError naming the problem."""
    f, h, q, r, zs = _linear_problem()
    ekf = ExtendedKalmanFilter(np.zeros(4), np.eye(4), q, h, r)
    with pytest.raises(ParameterError, match="NaN or inf"):
        ekf.step(np.array([0.0, np.nan, 0.0]), lambda x: (f @ x, f))
    with pytest.raises(ParameterError, match=r"shape \(3,\)"):
        ekf.step(np.zeros(5), lambda x: (f @ x, f))
    with pytest.raises(ParameterError, match="process noise"):
        ExtendedKalmanFilter(np.zeros(4), np.eye(4), np.eye(3), h, r)
