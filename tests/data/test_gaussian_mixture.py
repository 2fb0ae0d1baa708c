"""Tests of cdsp.data.gaussian_mixture: EM initialisation, responsibilities, regression matrices."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from cdsp.data.gaussian_mixture import GaussianMixture, JointMixture, fit_joint_mixture
from cdsp.exceptions import DemonstrationError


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


def test_regression_recovers_a_linear_field():
    """GMR of data from xdot = A x returns A (one component)."""
    rng = np.random.default_rng(1)
    a = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    x = rng.normal(size=(2000, 2))
    joint = fit_joint_mixture(x, x @ a.T, 1)
    a_fit, b_fit = joint.regression()
    np.testing.assert_allclose(a_fit[0], a, atol=1e-3)
    np.testing.assert_allclose(b_fit[0], 0.0, atol=1e-3)


def test_em_is_deterministic_and_bic_picks_from_range():
    """Same seed, same mixture; 'bic' picks K in the candidate range."""
    rng = np.random.default_rng(2)
    x = np.vstack([rng.normal(c, 0.1, size=(200, 2)) for c in ([0, 0], [3, 0], [0, 3])])
    v = -x
    j1 = fit_joint_mixture(x, v, 3, seed=5)
    j2 = fit_joint_mixture(x, v, 3, seed=5)
    np.testing.assert_array_equal(j1.means, j2.means)
    jb = fit_joint_mixture(x, v, "bic", bic_range=(1, 2, 3, 4))
    assert jb.n_components in (3, 4)
    assert isinstance(jb, JointMixture) and jb.position_marginal().dim == 2


@pytest.mark.parametrize("k", [0, -1, 2.5, "many"])
def test_bad_component_counts(k):
    """Non-positive, fractional or unknown K values are refused."""
    with pytest.raises(ValueError):
        fit_joint_mixture(np.zeros((10, 2)), np.zeros((10, 2)), k)


def test_too_few_samples_for_k():
    """Asking for more components than the data supports is a DemonstrationError."""
    with pytest.raises(DemonstrationError, match="too few samples"):
        fit_joint_mixture(np.random.default_rng(0).normal(size=(5, 2)), np.zeros((5, 2)), 4)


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
