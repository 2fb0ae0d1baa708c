"""Tests of cdsp.learn.state_dependent.convex_step: the condition's operators and one convex step."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.certificates.contraction import (
    pointwise_condition_matrices,
    pointwise_max_eigenvalues,
)
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.learn.state_dependent import convex_step
from cdsp.learn.state_dependent.training import metric_mixture


def _mixture(rng, k=3, d=2):
    return GaussianMixture(np.ones(k) / k, rng.normal(size=(k, d)), np.array([np.eye(d) * 0.3] * k))


@pytest.mark.parametrize("dim", [2, 3])
def test_operators_reproduce_the_condition_matrices(dim):
    """Q(z) is linear in the M_j (fixed field) and affine in the A_k (fixed metric), exactly."""
    rng = np.random.default_rng(1)
    mixture = _mixture(rng, 3, dim)
    weights = metric_mixture(mixture, 0.3)
    a = rng.normal(size=(3, dim, dim))
    metrics = np.array([np.eye(dim) + 0.2 * s * np.diag(np.arange(1, dim + 1)) for s in range(3)])
    z = rng.normal(size=(7, dim))
    expected = pointwise_condition_matrices(z, mixture, a, weights, metrics, 0.8)
    operator = convex_step.condition_operator(z, mixture, a, weights, 0.8)
    m = np.concatenate([mj[np.triu_indices(dim)] for mj in metrics])
    np.testing.assert_allclose(np.einsum("c,ncij->nij", m, operator), expected, atol=1e-12)
    constant, linear = convex_step.field_condition_operator(z, mixture, weights, metrics, 0.8)
    np.testing.assert_allclose(constant + np.einsum("c,ncij->nij", a.ravel(), linear), expected, atol=1e-12)


def test_joint_step_moves_towards_the_data_within_the_condition():
    """From a contracting pair towards an expanding least-squares target: the step moves A_k
    towards the data, yet (small step) the exact condition still holds at the sample states."""
    rng = np.random.default_rng(4)
    mixture = _mixture(rng)
    z_fit = rng.normal(size=(300, 2))
    v_fit = 0.5 * z_fit  # the best unconstrained field is expanding: A_k = 0.5 I
    states = rng.normal(size=(120, 2))
    a0 = np.repeat(-np.eye(2)[None], 3, axis=0)
    metrics0 = np.repeat(np.eye(2)[None], 3, axis=0)
    terms = convex_step.least_squares_terms(z_fit, v_fit, mixture)
    a, metrics, status, _ = convex_step.joint_step(terms, states, mixture, mixture, a0, metrics0, 1.0, margin=0.05,
                                                   step_weight=1.0, min_eigenvalue=1e-2)  # fmt: skip
    assert a is not None and "Solved" in status
    assert np.trace(a, axis1=1, axis2=2).mean() > np.trace(a0, axis1=1, axis2=2).mean()  # moved towards 0.5 I
    assert pointwise_max_eigenvalues(states, mixture, a, mixture, metrics, 1.0).max() < 0
    assert np.linalg.eigvalsh(metrics).min() >= 1e-2 - 1e-8


def test_the_condition_evaluator_matches_the_pointwise_eigenvalues():
    """ConditionEvaluator (mixture terms computed once) gives the certificate's largest eigenvalues, in 2-D and 3-D."""
    rng = np.random.default_rng(7)
    for dim in (2, 3):
        mixture = _mixture(rng, 3, dim)
        weights = metric_mixture(mixture, 0.3)
        z, a = rng.normal(size=(11, dim)), rng.normal(size=(3, dim, dim))
        metrics = np.array([np.eye(dim) * s for s in (1.0, 1.5, 0.5)])
        evaluator = convex_step.ConditionEvaluator(z, mixture, weights)
        np.testing.assert_allclose(evaluator.max_eigenvalues(a, metrics, 0.7),
                                   pointwise_max_eigenvalues(z, mixture, a, weights, metrics, 0.7), atol=1e-10)  # fmt: skip


def test_least_squares_terms_are_the_velocity_error():
    """a^T G a - 2 c^T a + mean |v|^2 is the mean squared error of the field sum_k h_k A_k z."""
    rng = np.random.default_rng(8)
    mixture = _mixture(rng)
    z, v, a = rng.normal(size=(50, 2)), rng.normal(size=(50, 2)), rng.normal(size=(3, 2, 2))
    gram, cross = convex_step.least_squares_terms(z, v, mixture)
    f = np.einsum("nk,kij,nj->ni", mixture.responsibilities(z), a, z)
    direct = np.mean(np.sum((f - v) ** 2, axis=1))
    assert a.ravel() @ gram @ a.ravel() - 2 * cross @ a.ravel() + np.mean(np.sum(v**2, axis=1)) == pytest.approx(direct)
