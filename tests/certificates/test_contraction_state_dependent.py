"""Tests of the pointwise (state-dependent metric) condition in cdsp.certificates.contraction."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.certificates.contraction import (
    face_exit_points,
    generalised_squared_distance,
    lmi_matrices,
    pointwise_condition_matrices,
    pointwise_max_eigenvalues,
    responsibilities_and_gradients,
    verify_pointwise_condition,
)
from cdsp.certificates.region import Box
from cdsp.data.gaussian_mixture import GaussianMixture


def _mixture(rng, k, d):
    return GaussianMixture(rng.dirichlet(np.ones(k)), rng.uniform(-1, 1, (k, d)),
                           np.array([np.eye(d) * rng.uniform(0.1, 0.5) for _ in range(k)]))  # fmt: skip


@pytest.mark.parametrize("dim", [2, 3])
def test_responsibility_gradients_match_finite_differences(dim):
    """grad h_k equals the central finite difference of h_k."""
    rng = np.random.default_rng(0)
    mixture = _mixture(rng, 4, dim)
    z = rng.normal(size=(20, dim)) * 0.5
    _, grad = responsibilities_and_gradients(mixture, z)
    step = 1e-6
    for axis in range(dim):
        e = np.zeros(dim)
        e[axis] = step
        fd = (mixture.responsibilities(z + e) - mixture.responsibilities(z - e)) / (2 * step)
        np.testing.assert_allclose(grad[:, :, axis], fd, atol=1e-6)


def test_constant_metric_reduces_to_the_weighted_lmis():
    """With every M_j = M, Mdot = 0 and the condition is sum_k h_k (A_k^T M + M A_k + gamma M)."""
    rng = np.random.default_rng(1)
    k, d = 3, 2
    mixture = _mixture(rng, k, d)
    a = rng.normal(size=(k, d, d))
    metric = np.array([[2.0, 0.3], [0.3, 1.0]])
    z = rng.normal(size=(15, d))
    q = pointwise_condition_matrices(z, mixture, a, mixture, np.repeat(metric[None], k, 0), 0.7)
    expected = np.einsum("nk,kij->nij", mixture.responsibilities(z), lmi_matrices(a, metric, 0.7))
    np.testing.assert_allclose(q, expected, atol=1e-12)


def test_condition_gives_decay_of_the_generalised_distance():
    """dV/dt = e^T (J^T M + M J + Mdot) e: checked against a finite difference along the field."""
    rng = np.random.default_rng(2)
    k, d = 3, 2
    mixture, weights = _mixture(rng, k, d), _mixture(rng, k, d)
    a = rng.normal(size=(k, d, d))
    metrics = np.array([np.eye(d) + 0.3 * np.diag(rng.uniform(0, 1, d)) for _ in range(k)])
    z = rng.normal(size=(10, d)) * 0.5
    f = np.einsum("nk,kij,nj->ni", mixture.responsibilities(z), a, z)
    step = 1e-6
    dv = (generalised_squared_distance(z + step * f, weights, metrics)
          - generalised_squared_distance(z - step * f, weights, metrics)) / (2 * step)  # fmt: skip
    q = pointwise_condition_matrices(z, mixture, a, weights, metrics, 0.0)
    np.testing.assert_allclose(dv, np.einsum("ni,nij,nj->n", z, q, z), rtol=1e-5, atol=1e-8)


def test_verification_flags_an_unstable_model():
    """A model with an unstable component fails the dense check (positive margin), a stable one passes."""
    rng = np.random.default_rng(3)
    k, d = 2, 2
    mixture = _mixture(rng, k, d)
    box = Box([-1.5, -1.5], [1.5, 1.5])
    stable = np.array([-np.eye(d) * 2.0, np.array([[-2.0, 1.0], [-1.0, -2.0]])])
    metrics = np.repeat(np.eye(d)[None], k, 0)
    good = verify_pointwise_condition(mixture, stable, mixture, metrics, 1.0, box, 30)
    assert good["margin"] < 0 and good["n_checked"] == 900 and good["level"] > 0
    assert good["lipschitz_margin"] >= good["margin"]
    bad = verify_pointwise_condition(mixture, -stable, mixture, metrics, 1.0, box, 30)
    assert bad["margin"] > 0
    eig = pointwise_max_eigenvalues(box.grid(30), mixture, -stable, mixture, metrics, 1.0)
    assert bad["margin"] == pytest.approx(eig.max())


def test_boundary_argument_sets_the_certified_level():
    """A field entering the box on every face certifies the whole box; one leaving it caps the level by V there."""
    rng = np.random.default_rng(6)
    k, d = 2, 2
    mixture = _mixture(rng, k, d)
    box = Box([-1.0, -2.0], [3.0, 1.0])
    metrics = np.repeat(np.eye(d)[None], k, 0)
    faces = box.boundary(20)
    inward = np.repeat(-2.0 * np.eye(d)[None], k, 0)  # f = -2 z: enters the box everywhere (goal 0 inside)
    assert not face_exit_points(faces, box, mixture, inward).any()
    whole = verify_pointwise_condition(mixture, inward, mixture, metrics, 1.0, box, 30)
    assert whole["exit_fraction"] == 0.0
    assert whole["level"] >= generalised_squared_distance(box.grid(30), mixture, metrics).max()
    # A rotation makes the field leave through part of the boundary: the level drops to V at those points.
    swirl = np.repeat(np.array([[-0.6, 3.0], [-3.0, -0.6]])[None], k, 0)
    exits = face_exit_points(faces, box, mixture, swirl)
    assert 0 < exits.mean() < 1
    capped = verify_pointwise_condition(mixture, swirl, mixture, metrics, 1.0, box, 30)
    v_faces = generalised_squared_distance(box.boundary(max(8, round(30 * 2.5))), mixture, metrics)
    assert capped["level"] < whole["level"] and capped["level"] <= v_faces.max()
