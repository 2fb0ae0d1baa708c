"""Extended Kalman filter with a linear measurement and the lag-one cross-covariance.

Model: ``x_t = f(x_{t-1}) + w_t``, ``w_t ~ N(0, Q)``; ``z_t = H x_t + v_t``, ``v_t ~ N(0, R)``.
The transition is linearised about the previous estimate (seed section 2.4: "the state
estimate from the previous time step is used as the point of linearization").

Besides the filtered ``x_{t|t}, P_{t|t}``, each step returns what the E-step of ANIE needs
about the pair ``(x_{t-1}, x_t)`` given ``z_{1:t}`` (the one-step fixed-lag smoother): the
smoothed ``x_{t-1|t}``, ``P_{t-1|t}`` and the cross-covariance
``P_{t,t-1|t} = P_{t|t} C^T`` with ``C = P_{t-1|t-1} F^T P_{t|t-1}^{-1}`` (which equals
``(I - K H) F P_{t-1|t-1}``). The seed names ``P_{t,t-1}`` without saying which estimate it
belongs to; we use the consistent joint of the pair given the data seen so far.

A plain-numpy filter rather than a library's: the Q function needs the lag-one quantities
and the linearisation at every step, which filterpy / pykalman do not expose together;
``tests/intent/test_ekf.py`` checks this filter against pykalman on a linear model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from cdsp.exceptions import ParameterError

#: ``transition(x) -> (f(x), df/dx)`` with shapes (n,) and (n, n).
Transition = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclasses.dataclass(frozen=True)
class FilterStep:
    """One EKF step.

    Attributes:
        x: filtered state x_{t|t}, shape (n,).
        p: filtered covariance P_{t|t}, shape (n, n).
        x_pred: predicted state x_{t|t-1}, shape (n,).
        p_pred: predicted covariance P_{t|t-1}, shape (n, n).
        x_prev: smoothed previous state x_{t-1|t}, shape (n,).
        p_prev: smoothed previous covariance P_{t-1|t}, shape (n, n).
        p_cross: cross-covariance Cov(x_t, x_{t-1} | z_{1:t}), shape (n, n).
        log_likelihood: log N(z_t; H x_{t|t-1}, S_t) of the innovation.
        jacobian: F = df/dx at x_{t-1|t-1}, shape (n, n).
    """

    x: np.ndarray
    p: np.ndarray
    x_pred: np.ndarray
    p_pred: np.ndarray
    x_prev: np.ndarray
    p_prev: np.ndarray
    p_cross: np.ndarray
    log_likelihood: float
    jacobian: np.ndarray


def _square(name: str, value: np.ndarray, n: int) -> np.ndarray:
    value = np.asarray(value, dtype=np.float64)
    if value.shape != (n, n) or not np.all(np.isfinite(value)):
        raise ParameterError(f"expected a finite {name} of shape ({n}, {n}), got {value.shape}")
    return value


class ExtendedKalmanFilter:
    """EKF for ``x_t = f(x_{t-1}) + w``, ``z = H x + v``.

    Args:
        x0: initial mean, shape (n,).
        p0: initial covariance, shape (n, n).
        process_noise: Q, shape (n, n).
        measurement_matrix: H, shape (m, n).
        measurement_noise: R, shape (m, m).
    """

    def __init__(self, x0, p0, process_noise, measurement_matrix, measurement_noise) -> None:
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.ndim != 1 or not np.all(np.isfinite(x0)):
            raise ParameterError(f"expected a finite initial state of shape (n,), got {x0.shape}")
        n = x0.shape[0]
        h = np.asarray(measurement_matrix, dtype=np.float64)
        if h.ndim != 2 or h.shape[1] != n or not np.all(np.isfinite(h)):
            raise ParameterError(f"expected a finite measurement matrix of shape (m, {n}), got {h.shape}")
        self.h = h
        self.q = _square("process noise Q", process_noise, n)
        self.r = _square("measurement noise R", measurement_noise, h.shape[0])
        self.x = x0.copy()
        self.p = _square("initial covariance P0", p0, n).copy()

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    def check_measurement(self, z) -> np.ndarray:
        """A finite float64 measurement of shape (m,), or a :class:`ParameterError`."""
        z = np.asarray(z, dtype=np.float64)
        m = self.h.shape[0]
        if z.shape != (m,):
            raise ParameterError(f"expected a measurement of shape ({m},), got {z.shape}")
        if not np.all(np.isfinite(z)):
            bad = int(np.flatnonzero(~np.isfinite(z))[0])
            raise ParameterError(f"measurement contains NaN or inf (entry {bad})")
        return z

    def step(self, z, transition: Transition) -> FilterStep:
        """Predict with ``transition``, then update with measurement ``z``.

        Args:
            z: shape (m,).
            transition: ``x -> (f(x), df/dx)``.

        Returns:
            The :class:`FilterStep`; the filter's state becomes ``x_{t|t}, P_{t|t}``.
        """
        z = self.check_measurement(z)
        x_prev, p_prev = self.x, self.p
        x_pred, f_jac = transition(x_prev)
        p_pred = f_jac @ p_prev @ f_jac.T + self.q
        p_pred = 0.5 * (p_pred + p_pred.T)
        innovation = z - self.h @ x_pred
        s = self.h @ p_pred @ self.h.T + self.r
        s_chol = np.linalg.cholesky(0.5 * (s + s.T))
        # K = P H^T S^-1 via two triangular solves on the Cholesky factor.
        ph = p_pred @ self.h.T
        gain = np.linalg.solve(s_chol.T, np.linalg.solve(s_chol, ph.T)).T
        white = np.linalg.solve(s_chol, innovation)
        log_lik = -0.5 * (white @ white) - np.log(np.diag(s_chol)).sum() - 0.5 * len(z) * np.log(2 * np.pi)
        x_new = x_pred + gain @ innovation
        i_kh = np.eye(self.n) - gain @ self.h
        p_new = i_kh @ p_pred @ i_kh.T + gain @ self.r @ gain.T  # Joseph form: stays symmetric PSD
        # Lag-one smoother: C = P_{t-1} F^T P_pred^-1.
        smoother = np.linalg.solve(p_pred, f_jac @ p_prev).T
        x_smooth = x_prev + smoother @ (x_new - x_pred)
        p_smooth = p_prev + smoother @ (p_new - p_pred) @ smoother.T
        p_cross = p_new @ smoother.T
        self.x, self.p = x_new, p_new
        return FilterStep(
            x=x_new, p=p_new, x_pred=x_pred, p_pred=p_pred, x_prev=x_smooth,
            p_prev=0.5 * (p_smooth + p_smooth.T), p_cross=p_cross, log_likelihood=float(log_lik),
            jacobian=f_jac,
        )
