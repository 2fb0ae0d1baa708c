"""Tests of the convex steps of cdsp-sd: the metric SDP for a fixed field, the field under a fixed metric."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp.contraction import pointwise_condition_matrices, pointwise_max_eigenvalues
from cdsp.gmm import GaussianMixture
from cdsp.learn import metric_sdp
from cdsp.learn import state_dependent

FAST = dict(n_components=3, refine_samples=100, refine_iterations=10)
SD_CONVEX = dict(demo_points=40, region_points=32, spare_points=16, check_per_axis=40,
                 n_bases=0, alternations=3, convex_seconds=5.0, pool_points=1024)  # fmt: skip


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


def test_metric_sdp_certifies_a_contracting_field_and_not_an_expanding_one():
    """A stable field gets M_j (normalised, >= eps I) meeting the condition; A_k = +I gets negative slack."""
    rng = np.random.default_rng(2)
    mixture = _mixture(rng)
    a = np.array([-2.0 * np.eye(2) + s * np.array([[0.0, 1.0], [-1.0, 0.0]]) for s in range(3)])
    z = rng.normal(size=(200, 2))
    sol = metric_sdp.solve_metric_sdp(metric_sdp.condition_operator(z, mixture, a, mixture, 1.0), 3, 2, 0.05)
    assert sol.slack > 0.5
    assert np.trace(sol.metrics, axis1=1, axis2=2).sum() == pytest.approx(6.0, rel=1e-6)
    assert np.linalg.eigvalsh(sol.metrics).min() >= 0.05 - 1e-6
    assert pointwise_max_eigenvalues(z, mixture, a, mixture, sol.metrics, 1.0).max() <= -sol.slack + 1e-6
    bad = metric_sdp.solve_metric_sdp(metric_sdp.condition_operator(z, mixture, np.repeat(np.eye(2)[None], 3, 0),
                                                                    mixture, 1.0), 3, 2)  # fmt: skip
    assert bad.slack < 0


def test_spread_objective_keeps_the_floor_and_every_state_inside():
    """Mean-slack metric: every state at least at the floor (with the per-state slack reported as the least)."""
    rng = np.random.default_rng(3)
    mixture = _mixture(rng)
    a = np.array([-1.5 * np.eye(2) + s * np.array([[0.0, 0.7], [-0.7, 0.0]]) for s in range(3)])
    z = rng.normal(size=(150, 2))
    op = metric_sdp.condition_operator(z, mixture, a, mixture, 1.0)
    sol = metric_sdp.solve_metric_sdp(op, 3, 2, spread=(0.01, 0.5))
    assert 0.01 - 1e-6 <= sol.slack <= 0.5 + 1e-6
    assert pointwise_max_eigenvalues(z, mixture, a, mixture, sol.metrics, 1.0).max() <= -0.01 + 1e-6


def test_field_step_meets_the_condition_the_unconstrained_fit_violates():
    """Least squares towards an expanding field: the constrained A_k meet Q <= -margin I at the states."""
    rng = np.random.default_rng(4)
    mixture = _mixture(rng)
    z_fit = rng.normal(size=(300, 2))
    v_fit = 0.5 * z_fit  # the best unconstrained field is expanding: A_k = 0.5 I
    metrics = np.repeat(np.eye(2)[None], 3, axis=0)
    states = rng.normal(size=(120, 2))
    a0 = np.repeat(-np.eye(2)[None], 3, axis=0)
    free = state_dependent.reproduction_field(mixture, a0, z_fit, v_fit,
                                              state_dependent.StateDependentOptions(correction_spread=0.0), 0)  # fmt: skip
    assert pointwise_max_eigenvalues(states, mixture, free, mixture, metrics, 1.0).max() > 0
    a, status, _ = metric_sdp.fit_field(z_fit, v_fit, states, mixture, mixture, metrics, 1.0, a0, margin=0.05,
                                        ridge=1e-6)  # fmt: skip
    assert "Solved" in status
    assert pointwise_max_eigenvalues(states, mixture, a, mixture, metrics, 1.0).max() <= -0.05 + 1e-6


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


def test_alternating_scheme_runs_and_is_verified(spiral2d):
    """The alternating scheme (metric SDP, then field step) records its rounds and their grid margins."""
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_CONVEX, "scheme": "alternating"}, **FAST)
    (stage,) = [s for s in p.info["stages"] if s["problem"] == "convex alternation"]
    assert stage["rounds"] and all("margin" in r for r in stage["rounds"])
    assert p.certified_margin < 0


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


def test_bad_scheme_is_refused(spiral2d):
    """An unknown scheme name gets a ParameterError naming the option."""
    with pytest.raises(cdsp.exceptions.ParameterError, match="scheme"):
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options={"scheme": "bogus"}, **FAST)


def test_homotopy_candidates_are_verified(spiral2d):
    """The (off by default) homotopy records each lambda tried; every returned candidate passed the grid check."""
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_CONVEX, "alternations": 0, "homotopy": True,
                                                          "homotopy_steps": 2}, **FAST)  # fmt: skip
    (stage,) = [s for s in p.info["stages"] if s["problem"] == "metric SDP homotopy"]
    assert [e["lambda"] for e in stage["attempts"]][0] == 1.0 and len(stage["attempts"]) in (1, 3)
    assert all(e["margin"] < 0 for e in stage["attempts"] if e["passed"])
    assert p.certified_margin < 0


def test_background_component_keeps_the_constant_certificate():
    """The broad component added at the goal leaves every LMI of the base's constant metric satisfied."""
    from cdsp.contraction import lmi_max_eigenvalue
    from cdsp.region import Box

    rng = np.random.default_rng(6)
    mixture = _mixture(rng)
    base = state_dependent.ConvexBase("b", mixture, np.repeat(-np.eye(2)[None], 3, 0), np.eye(2))
    options = state_dependent.StateDependentOptions()
    out = state_dependent.with_background(base, Box([-2.0, -2.0], [2.0, 2.0]), 1.0, options)
    assert out.mixture.n_components == 4 and out.mixture.priors.sum() == pytest.approx(1.0)
    assert lmi_max_eigenvalue(out.a, out.metric, 1.0) < 0
    far = np.array([[1.9, -1.9]])
    assert out.mixture.responsibilities(far)[0, -1] > 0.5  # it dominates far from the components
