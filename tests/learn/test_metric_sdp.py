"""Tests of the convex steps of cdsp-sd: the metric SDP for a fixed field, the field under a fixed metric."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp.certificates.contraction import (
    pointwise_condition_matrices,
    pointwise_max_eigenvalues,
)
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.learn import metric_sdp, state_dependent

FAST = dict(n_components=3, refine_samples=100, refine_iterations=10)
SD_CONVEX = dict(demo_points=40, region_points=32, spare_points=16, check_per_axis=40,
                 n_bases=0, alternations=3, pool_points=1024)  # fmt: skip


def _mixture(rng, k=3, d=2):
    return GaussianMixture(np.ones(k) / k, rng.normal(size=(k, d)), np.array([np.eye(d) * 0.3] * k))


@pytest.mark.parametrize("dim", [2, 3])
def test_operators_reproduce_the_condition_matrices(dim):
    """Q(z) is linear in the M_j (fixed field) and affine in the A_k (fixed metric), exactly."""
    rng = np.random.default_rng(1)
    mixture = _mixture(rng, 3, dim)
    weights = state_dependent.metric_mixture(mixture, 0.3)
    a = rng.normal(size=(3, dim, dim))
    metrics = np.array([np.eye(dim) + 0.2 * s * np.diag(np.arange(1, dim + 1)) for s in range(3)])
    z = rng.normal(size=(7, dim))
    expected = pointwise_condition_matrices(z, mixture, a, weights, metrics, 0.8)
    operator = metric_sdp.condition_operator(z, mixture, a, weights, 0.8)
    m = np.concatenate([mj[np.triu_indices(dim)] for mj in metrics])
    np.testing.assert_allclose(np.einsum("c,ncij->nij", m, operator), expected, atol=1e-12)
    constant, linear = metric_sdp.field_condition_operator(z, mixture, weights, metrics, 0.8)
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
    terms = metric_sdp.least_squares_terms(z_fit, v_fit, mixture)
    a, metrics, status, _ = metric_sdp.joint_step(terms, states, mixture, mixture, a0, metrics0, 1.0, margin=0.05,
                                                 step_weight=1.0, min_eigenvalue=1e-2)  # fmt: skip
    assert a is not None and "Solved" in status
    assert np.trace(a, axis1=1, axis2=2).mean() > np.trace(a0, axis1=1, axis2=2).mean()  # moved towards 0.5 I
    assert pointwise_max_eigenvalues(states, mixture, a, mixture, metrics, 1.0).max() < 0
    assert np.linalg.eigvalsh(metrics).min() >= 1e-2 - 1e-8


def test_convex_fit_is_certified_on_the_grid_and_never_worse(spiral2d):
    """Default cdsp-sd path: convex steps are verified on the grid; the selection is the least training SEA."""
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    (stage,) = [s for s in p.info["stages"] if s["problem"] == "convex sequential"]
    assert stage["rounds"] and stage["iterations"] >= 1
    assert all(r["passed"] for r in stage["rounds"] if r.get("accepted"))
    assert p.certified_margin < 0 and p.verify()["margin"] == pytest.approx(p.certified_margin)
    constant = cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_CONVEX, "alternations": 0}, **FAST)
    assert constant.info["selected"].endswith("(constant M)")
    assert p.info["reproduction_sea_scaled"] <= constant.info["reproduction_sea_scaled"] + 1e-12


def test_a_convex_step_failing_the_check_is_refused(spiral2d, monkeypatch):
    """Steps that break the condition (towards -10 A_k) are refused by the exact check, never selected."""
    real = metric_sdp.joint_step

    def broken(*args, **kwargs):
        a, metrics, status, seconds = real(*args, **kwargs)
        return (None if a is None else -10.0 * a), metrics, status, seconds  # even a quarter step is unstable

    monkeypatch.setattr(metric_sdp, "joint_step", broken)
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    (stage,) = [s for s in p.info["stages"] if s["problem"] == "convex sequential"]
    assert stage["rounds"] and not any(r.get("accepted") for r in stage["rounds"])
    assert p.info["selected"].endswith("(constant M)") and p.certified_margin < 0


def test_background_component_keeps_the_constant_certificate():
    """The broad component added at the goal leaves every LMI of the base's constant metric satisfied."""
    from cdsp.certificates.contraction import lmi_max_eigenvalue
    from cdsp.certificates.region import Box

    rng = np.random.default_rng(6)
    mixture = _mixture(rng)
    base = state_dependent.ConvexBase("b", mixture, np.repeat(-np.eye(2)[None], 3, 0), np.eye(2))
    options = state_dependent.StateDependentOptions()
    out = state_dependent.with_background(base, Box([-2.0, -2.0], [2.0, 2.0]), 1.0, options)
    assert out.mixture.n_components == 4 and out.mixture.priors.sum() == pytest.approx(1.0)
    assert lmi_max_eigenvalue(out.a, out.metric, 1.0) < 0
    far = np.array([[1.9, -1.9]])
    assert out.mixture.responsibilities(far)[0, -1] > 0.5  # it dominates far from the components
