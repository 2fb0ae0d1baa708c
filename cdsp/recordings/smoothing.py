"""Kalman (Rauch-Tung-Striebel) smoothing of recorded signals, with their velocities.

The model is the one of the seed's demonstration pipeline, a Kalman filter that estimates
position, velocity and acceleration: per coordinate, a constant-acceleration state
``(y, ydot, yddot)`` driven by white jerk of spectral density ``q`` and measured with white
noise of variance ``r``. The forward Kalman filter and the backward RTS pass give the
smoothed state at every sample.

Why this and not Savitzky-Golay: the state-space model takes each step's own ``dt``, so
uneven clocks need no resampling first; the velocity is the model's own state, consistent
with the smoothed position, and the ends of the motion are treated by the same model rather
than by a one-sided polynomial window; and there is a single parameter with a plain meaning.
The steady-state smoother's gain is ``1 / (1 + (r / q) w^6)`` (the Wiener filter of this
model), a sixth-order low-pass whose cutoff is ``w_c = (q / r)^(1/6)``; so the user gives the
cutoff frequency and ``q = r w_c^6`` follows. The smoothed mean depends only on ``q / r``.

Written here (about forty lines of NumPy) because the maintained Python Kalman packages are
either unmaintained (filterpy, last release 2018) or would add a dependency for this one
linear smoother; the covariance recursion is shared by the coordinates (same model, same
noise), so only the means are carried per coordinate.
"""

from __future__ import annotations

import numpy as np

#: Prior standard deviation of the initial velocity and acceleration, relative to the
#: signal's range per second (diffuse: the data decide).
_DIFFUSE = 1e3


def rts_smooth(t: np.ndarray, y: np.ndarray, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Smooth samples ``y`` taken at times ``t`` and estimate their time derivative.

    Args:
        t: shape (n,) [s], strictly increasing (steps may be uneven).
        y: shape (n, d) [any unit].
        cutoff_hz: the smoother's cutoff frequency [Hz]; content well below it passes,
            noise well above it is removed.

    Returns:
        ``(y_smooth, ydot)``: shapes (n, d) [unit] and (n, d) [unit / s].
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n, d = y.shape
    r = 1.0  # the mean depends on q / r only
    # Per-sample noise r is white noise of density r * dt; the white-jerk model's steady-state
    # smoother then halves the amplitude at omega_c with omega_c^6 = q / (r dt).
    dt_typical = float(np.median(np.diff(t))) if n > 1 else 1.0
    q = r * dt_typical * (2.0 * np.pi * cutoff_hz) ** 6
    span = max(float(np.ptp(y, axis=0).max()), 1e-12)
    duration = max(float(t[-1] - t[0]), 1e-12)
    h = np.array([1.0, 0.0, 0.0])

    means = np.zeros((n, 3, d))  # filtered
    covs = np.zeros((n, 3, 3))
    pred_means = np.zeros((n, 3, d))
    pred_covs = np.zeros((n, 3, 3))
    transitions = np.zeros((n, 3, 3))
    mean = np.zeros((3, d))
    mean[0] = y[0]
    cov = np.diag([r, (_DIFFUSE * span / duration) ** 2, (_DIFFUSE * span / duration**2) ** 2])
    for i in range(n):
        if i > 0:
            dt = t[i] - t[i - 1]
            f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
            noise = q * np.array(
                [
                    [dt**5 / 20, dt**4 / 8, dt**3 / 6],
                    [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                    [dt**3 / 6, dt**2 / 2, dt],
                ]
            )
            mean = f @ mean
            cov = f @ cov @ f.T + noise
            transitions[i] = f
        pred_means[i], pred_covs[i] = mean, cov
        innovation_var = h @ cov @ h + r
        gain = cov @ h / innovation_var  # (3,)
        mean = mean + np.outer(gain, y[i] - mean[0])
        cov = cov - np.outer(gain, h @ cov)
        cov = 0.5 * (cov + cov.T)
        means[i], covs[i] = mean, cov

    smoothed = means.copy()
    for i in range(n - 2, -1, -1):
        f = transitions[i + 1]
        back = covs[i] @ f.T @ np.linalg.inv(pred_covs[i + 1])
        smoothed[i] = means[i] + back @ (smoothed[i + 1] - pred_means[i + 1])
    return smoothed[:, 0, :], smoothed[:, 1, :]
