"""Tests of cdsp.data.gaussian_mixture: responsibilities and the checks of a mixture."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from cdsp.data.gaussian_mixture import GaussianMixture


def test_responsibilities_match_scipy_and_sum_to_one():
    """h_k(x) equals pi_k N_k(x) / sum_j pi_j N_j(x), vectorised over states."""
    rng = np.random.default_rng(0)
    means = rng.normal(size=(3, 2))
    covs = np.array([np.eye(2) * s for s in (0.5, 1.0, 2.0)])
    priors = np.array([0.2, 0.3, 0.5])
    mix = GaussianMixture(priors, means, covs)
    x = rng.normal(size=(10, 2))
    dens = np.column_stack([priors[k] * multivariate_normal(means[k], covs[k]).pdf(x) for k in range(3)])
    np.testing.assert_allclose(mix.responsibilities(x), dens / dens.sum(1, keepdims=True), rtol=1e-10)
    np.testing.assert_allclose(mix.responsibilities(x[3]), mix.responsibilities(x)[3])


def test_responsibilities_far_from_every_component_stay_finite():
    """No 0/0 far away from all components (log-sum-exp shift)."""
    mix = GaussianMixture(np.array([0.5, 0.5]), np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([np.eye(2) * 1e-3] * 2))
    h = mix.responsibilities(np.array([[1e3, 1e3]]))
    assert np.all(np.isfinite(h)) and h.sum() == pytest.approx(1.0)


@pytest.mark.parametrize(
    "priors, means, covs",
    [
        ([0.5, 0.6], [[0, 0], [1, 1]], [np.eye(2)] * 2),
        ([1.0], [[0, 0]], [[[1.0, 2.0], [2.0, 1.0]]]),
        ([1.0], [[np.nan, 0]], [np.eye(2)]),
        ([1.0], [[0, 0]], [np.eye(3)]),
    ],
)
def test_invalid_mixtures_are_refused(priors, means, covs):
    """Priors not summing to one, non-PD covariances, NaN and shape mismatches raise."""
    with pytest.raises(ValueError):
        GaussianMixture(np.array(priors, float), np.array(means, float), np.array(covs, float))
