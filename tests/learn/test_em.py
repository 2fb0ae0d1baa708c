"""Tests of cdsp.learn.em: EM of the joint mixture, its regression matrices, K by BIC."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.exceptions import DemonstrationError, ParameterError
from cdsp.learn.em import JointMixture, fit_joint_mixture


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
    with pytest.raises(ParameterError):
        fit_joint_mixture(np.zeros((10, 2)), np.zeros((10, 2)), k)


def test_too_few_samples_for_k():
    """Asking for more components than the data supports is a DemonstrationError."""
    with pytest.raises(DemonstrationError, match="too few samples"):
        fit_joint_mixture(np.random.default_rng(0).normal(size=(5, 2)), np.zeros((5, 2)), 4)