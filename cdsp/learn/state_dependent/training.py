"""What the convex scheme of ``cdsp-sd`` trains on: the metric's weights, the regression data, the states.

- The weights w_j of ``M(z) = sum_j w_j(z) M_j`` are the responsibilities of a *metric
  mixture* (:func:`metric_mixture`), smoother than the field's own.
- The regression data are the demonstrations plus corrective samples
  (:func:`corrective_samples`), which make the least-squares objective reproduction-aware.
- The condition is enforced at training states (an even subsample of the demonstrations and
  a Sobol sample of the region box) and evaluated on a pool of further Sobol states
  (:func:`training_states`).
"""

from __future__ import annotations

import numpy as np

from cdsp.certificates.region import Box
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.learn.options import StateDependentOptions


def metric_mixture(mixture: GaussianMixture, bandwidth: float) -> GaussianMixture:
    """The weights of M(z): the field's priors and means, covariances ``Sigma_j + s^2 I``.

    The field's responsibilities switch sharply between narrow components (their covariance
    floor is 0.01 in scaled units), and Mdot grows with the weights' gradients; widened
    covariances bound ``|grad w_j|`` by about ``|z - mu_j| / s^2`` so that the condition
    holds between the sample points too, not only at them.
    """
    widened = mixture.covariances + bandwidth**2 * np.eye(mixture.dim)[None]
    return GaussianMixture(mixture.priors, mixture.means, widened)


def corrective_samples(z: np.ndarray, v: np.ndarray, options: StateDependentOptions, seed: int):
    """The regression data of the ``cdsp-sd`` objective: the demonstrations plus corrective samples.

    Each demonstration state ``z_i`` is perturbed ``correction_copies`` times,
    ``z_i + delta`` with ``delta ~ N(0, correction_spread^2 I)``, and given the target
    velocity ``v_i - correction_gain * delta``: the demonstrated velocity plus a pull back
    onto the demonstration. Fitting these makes the field attract towards the demonstrated
    paths, which is what the swept error area of reproductions rewards; the plain velocity
    error only scores the field *on* the paths, where Euler reproductions do not stay.
    Deterministic for a seed.

    Returns:
        (states, velocities), shape (n (1 + copies), d) each.
    """
    if options.correction_spread <= 0 or options.correction_copies == 0:
        return z, v
    rng = np.random.default_rng(1000 + seed)
    delta = rng.normal(scale=options.correction_spread, size=(options.correction_copies * len(z), z.shape[1]))
    zc = np.vstack([z, np.tile(z, (options.correction_copies, 1)) + delta])
    vc = np.vstack([v, np.tile(v, (options.correction_copies, 1)) - options.correction_gain * delta])
    return zc, vc


def _even(n: int, m: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, m)).round().astype(int))


def training_states(z: np.ndarray, box: Box, options: StateDependentOptions, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The fixed training states (demonstration subsample + region Sobol) and the pool the exact condition is checked on.

    Both Sobol samples are scrambled with seeds derived from ``seed`` (deterministic), and
    differ from each other; neither includes a point of the verification grid (cell centres
    of a regular grid; a scrambled Sobol point lands on one with probability zero).
    """
    fixed = np.vstack([z[_even(len(z), options.demo_points)], box.sample(options.region_points, seed=2 * seed + 1)])
    pool = box.sample(options.pool_points, seed=2 * seed + 2)
    return fixed, pool
