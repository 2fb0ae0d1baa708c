"""Noise levels of ANIE's model calibrated to the data, instead of the seed's 0.1 I and 0.2 I.

The seed uses ``Q = 0.1 I`` and ``Sigma_z = 0.2 I`` (in its units). On the synthetic reaches
the measured position noise is a few millimetres and the one-step model residual about as
small, so 0.1 m^2 (a 30 cm standard deviation per frame) makes the EKF's covariances, and
with them the covariance terms of the Q function (seed eq. 2.4.14), orders of magnitude too
large: those terms then rank the goals by the network's curvature, not by the data. Both
levels are set here from what a robot would know without ground truth:

- :func:`measurement_noise`: the pre-filter's steady-state covariance of (position, velocity)
  per coordinate (:func:`cdsp.intent.camera.prefilter_steady_covariance`), from the camera's
  stated noise; position and velocity of a coordinate are correlated, so Sigma_z is block-wise.
- :func:`process_noise`: the covariance (diagonal) of the trained network's one-step residual
  ``x_{t+1} - f(x_t, g)`` on its own training reaches.
"""

from __future__ import annotations

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.intent.camera import prefilter_steady_covariance
from cdsp.intent.network import SigmoidNetwork


def measurement_noise(ts: float, noise_std: float, n_points: int = 4) -> np.ndarray:
    """Sigma_z for the measurement ``z = [positions (3 n_points); velocities (3 n_points)]``.

    Args:
        ts: frame period [s].
        noise_std: the camera's joint-position noise standard deviation [m].
        n_points: tracked points.

    Returns:
        shape (6 n_points, 6 n_points) [m^2, m^2/s, m^2/s^2].
    """
    if not (np.isfinite(noise_std) and noise_std > 0 and np.isfinite(ts) and ts > 0):
        raise ParameterError(f"expected positive ts and noise_std, got {ts} and {noise_std}")
    steady = prefilter_steady_covariance(ts, noise_std)[:2, :2]
    return np.kron(steady, np.eye(3 * n_points))


def process_noise(network: SigmoidNetwork, states, goals, derivatives, ts: float) -> np.ndarray:
    """Diagonal Q from the network's one-step residuals on its training samples.

    Args:
        network: the trained model.
        states, goals, derivatives: its training data, shapes (n, n_x), (n, n_g), (n, n_x).
        ts: frame period [s].

    Returns:
        shape (n_x, n_x), diagonal [m^2, m^2/s^2].
    """
    x = np.asarray(states, dtype=np.float64)
    g = np.asarray(goals, dtype=np.float64)
    y = np.asarray(derivatives, dtype=np.float64)
    if x.ndim != 2 or x.shape != y.shape or g.shape != (len(x), network.n_g) or len(x) < 2:
        raise ParameterError(f"expected states and derivatives (n, n_x) and goals (n, {network.n_g}) with n >= 2, "
                             f"got {x.shape}, {y.shape}, {g.shape}")
    residual = ts * (y - network(x, g))
    variance = np.var(residual, axis=0)
    return np.diag(np.maximum(variance, 1e-12))
