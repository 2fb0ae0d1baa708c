"""Tests of cdsp.learn.constant_metric.problem: the symbolic problems evaluate what they claim."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.learn.constant_metric import problem as problems


def _evaluate(built, x, p):
    f = ca.Function("eval", [built.nlp["x"], built.nlp["p"]], [built.nlp["f"], built.nlp["g"]])
    out = f(x, p)
    return float(out[0]), np.asarray(out[1]).ravel()


def test_layout_pack_unpack_round_trip():
    """Layout packs named blocks and unpacks the same values."""
    layout = problems.Layout((("a", (2, 2, 2)), ("b", (3,))))
    values = {"a": np.arange(8.0).reshape(2, 2, 2), "b": np.array([1.0, 2.0, 3.0])}
    back = layout.unpack(layout.pack(values))
    for key in values:
        np.testing.assert_array_equal(back[key], values[key])
    assert layout.size == 11


@pytest.mark.parametrize("dim", [2, 3])
def test_regression_objective_is_the_velocity_error(dim):
    """The Gram-matrix objective equals mean |sum_k h_k A_k z - v|^2 minus a constant."""
    rng = np.random.default_rng(0)
    k, n = 3, 50
    z, v = rng.normal(size=(n, dim)), rng.normal(size=(n, dim))
    h = rng.dirichlet(np.ones(k), size=n)
    a = rng.normal(size=(k, dim, dim))
    phi = (h[:, :, None] * z[:, None, :]).reshape(n, k * dim)
    built = problems.regression_problem(k, dim, True)
    p = built.parameters.pack({"gram": phi.T @ phi / n, "cross": phi.T @ v / n, "gamma": 1.0, "margin": 0.0, "ridge": 0.0})
    metric = np.eye(dim) * 1.2
    x = built.variables.pack({"a": a, "metric_factor": problems.factor_from_metric(metric),
                              "slack": problems.slack_from_lmis(a, metric, 1.0, 0.0)})
    f, _ = _evaluate(built, x, p)
    direct = np.mean(np.sum((np.einsum("nk,kij,nj->ni", h, a, z) - v) ** 2, axis=1))
    assert f + np.mean(np.sum(v**2, axis=1)) == pytest.approx(direct, rel=1e-10)


def test_constraints_vanish_at_a_feasible_point():
    """For A_k satisfying the LMIs, the matching slacks make every residual zero."""
    dim, k = 2, 2
    metric = np.array([[1.3, 0.2], [0.2, 0.7]])
    metric *= dim / np.trace(metric)
    a = np.array([-2.0 * np.eye(dim), [[-3.0, 1.0], [-1.0, -3.0]]])
    built = problems.regression_problem(k, dim, True)
    x = built.variables.pack({"a": a, "metric_factor": problems.factor_from_metric(metric),
                              "slack": problems.slack_from_lmis(a, metric, 1.0, 1e-4)})
    p = built.parameters.pack({"gram": np.eye(k * dim), "cross": np.zeros((k * dim, dim)), "gamma": 1.0,
                               "margin": 1e-4, "ridge": 0.0})
    _, g = _evaluate(built, x, p)
    np.testing.assert_allclose(g, 0.0, atol=1e-12)
    np.testing.assert_allclose(problems.metric_from_factor(problems.factor_from_metric(metric), dim), metric)


@pytest.mark.parametrize("dim", [2, 3])
def test_joint_objective_matches_numpy(dim):
    """The joint (MX) objective equals the numpy mixture-regression velocity error."""
    rng = np.random.default_rng(1)
    k, n = 3, 40
    z, v = rng.normal(size=(n, dim)), rng.normal(size=(n, dim))
    covs = np.array([np.eye(dim) * s + 0.1 * np.ones((dim, dim)) for s in (0.5, 1.0, 2.0)])
    mix = GaussianMixture(np.array([0.2, 0.3, 0.5]), rng.normal(size=(k, dim)), covs)
    a = rng.normal(size=(k, dim, dim))
    built = problems.joint_problem(k, dim, n, False)
    x = built.variables.pack({"logits": np.log(mix.priors), "means": mix.means,
                              "chol": problems.cholesky_entries(mix.covariances), "a": a,
                              "slack": np.zeros(k * dim * (dim + 1) // 2)})
    p = built.parameters.pack({"z": z.T, "v": v.T, "gamma": 1.0, "margin": 0.0, "ridge": 0.0})
    f, _ = _evaluate(built, x, p)
    h = mix.responsibilities(z)
    direct = np.mean(np.sum((np.einsum("nk,kij,nj->ni", h, a, z) - v) ** 2, axis=1))
    assert f == pytest.approx(direct, rel=1e-10)
    np.testing.assert_allclose(
        problems.covariances_from_entries(problems.cholesky_entries(covs), dim), covs, rtol=1e-12
    )
