"""Tests of cdsp.learn.constant_metric.shooting_derivatives: the hand-written derivatives equal CasADi's own."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cdsp.learn.constant_metric.shooting import trajectory_problem
from cdsp.learn.constant_metric.shooting_derivatives import sparse_from_triplets


def _random_point(built, k, d, n_paths, n_nodes, rng, firsts=None):
    """Random variables, parameters and multipliers; ``firsts``: the paths' first columns (default: even paths)."""
    n = n_paths * n_nodes
    precisions = []
    for _ in range(k):
        m = rng.normal(size=(d, d))
        precisions.append(m @ m.T + d * np.eye(d))
    is_first = np.zeros(n)
    is_first[np.arange(0, n, n_nodes) if firsts is None else firsts] = 1.0
    gram = rng.normal(size=(k * d, k * d))
    params = built.parameters.pack({
        "gram": gram @ gram.T, "cross": rng.normal(size=(k * d, d)), "gamma": 0.3, "margin": 0.01, "ridge": 1e-3,
        "means": rng.normal(size=(k, d)), "precisions": np.array(precisions), "log_weights": rng.normal(size=k),
        "first": rng.normal(size=(d, n)), "is_first": is_first[None], "targets": rng.normal(size=(d, n)),
        "dt": rng.uniform(0.02, 0.3, size=(1, n)), "weight": 3.0,
    })  # fmt: skip
    return rng.normal(size=built.variables.size), params, rng.normal(size=built.n_constraints)


@pytest.mark.parametrize("k, d, n_paths, n_nodes, substeps, learn_metric", [
    (3, 2, 2, 5, 4, True), (2, 2, 3, 4, 1, True), (3, 3, 2, 4, 3, True), (4, 2, 2, 6, 4, False), (2, 1, 2, 3, 2, True),
])  # fmt: skip
def test_the_jacobian_and_hessian_are_casadis_own(k, d, n_paths, n_nodes, substeps, learn_metric, firsts=None):
    built = trajectory_problem(k, d, n_paths * n_nodes, substeps, learn_metric)
    x, p, f, g = (built.nlp[key] for key in ("x", "p", "f", "g"))
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", built.n_constraints)
    own_jacobian = ca.Function("j", [x, p], [g, ca.jacobian(g, x)])
    own_hessian = ca.Function("h", [x, p, lam_f, lam_g], [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])])
    rng = np.random.default_rng(k * 100 + d * 10 + substeps)
    for _ in range(3):  # random points, multipliers and Gaussians: far from any solution
        xv, params, lam = _random_point(built, k, d, n_paths, n_nodes, rng, firsts)
        values, jacobian = built.solver_options["jac_g"](xv, params)
        own_values, own = own_jacobian(xv, params)
        assert np.array_equal(np.array(values), np.array(own_values))
        scale = max(1.0, float(np.abs(np.array(own)).max()))
        assert np.abs(np.array(jacobian) - np.array(own)).max() <= 1e-12 * scale
        hessian = np.array(built.solver_options["hess_lag"](xv, params, 1.7, lam))
        own = np.array(own_hessian(xv, params, 1.7, lam))
        assert np.abs(hessian - own).max() <= 1e-12 * max(1.0, float(np.abs(own).max()))
        assert np.abs(hessian).max() > 0 and np.all(np.tril(hessian, -1) == 0)  # IPOPT reads the upper triangle


@pytest.mark.parametrize("n_columns, firsts", [
    (1, [0]),  # one path of one node: no interval starts at a node
    (7, [0, 1, 5]),  # uneven paths: 1, 4 and 2 nodes
    (4, [0, 1, 2, 3]),  # every interval a path's first
])  # fmt: skip
def test_the_derivatives_hold_for_any_paths(n_columns, firsts):
    test_the_jacobian_and_hessian_are_casadis_own(2, 2, 1, n_columns, 3, True, firsts)


def test_ipopt_reaches_the_same_solution_with_either_derivatives():
    k, d, n_paths, n_nodes = 2, 2, 2, 5
    built = trajectory_problem(k, d, n_paths * n_nodes, 4, True)
    _, params, _ = _random_point(built, k, d, n_paths, n_nodes, np.random.default_rng(7))
    values = built.parameters.unpack(params)
    values["precisions"] = np.array([np.eye(d) * 4.0] * k)
    # a contracting start: A_k = -I, nodes on its reproduction would be consistent; zero nodes are not
    start = built.variables.pack({"a": -np.array([np.eye(d)] * k), "metric_factor": [1.0, 0.0, 1.0],
                                  "slack": [1.0, 0.0, 1.0] * k, "nodes": np.zeros((d, n_paths * n_nodes))})  # fmt: skip
    params = built.parameters.pack(values)
    solutions = []
    for options in ({}, built.solver_options):
        solver = ca.nlpsol("s", "ipopt", built.nlp, {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                                                     **options})  # fmt: skip
        solution = solver(x0=start, p=params, lbg=0, ubg=0)
        assert solver.stats()["return_status"] == "Solve_Succeeded"
        solutions.append(np.array(solution["x"]).ravel())
    assert np.abs(solutions[0] - solutions[1]).max() <= 1e-8


def test_sparse_from_triplets_sums_duplicates_and_keeps_the_pattern():
    v = ca.MX.sym("v", 4)
    matrix = sparse_from_triplets(3, 2, np.array([0, 2, 0, 1]), np.array([1, 0, 1, 1]), v)
    assert matrix.sparsity().nnz() == 3
    value = np.array(ca.Function("f", [v], [matrix])([1.0, 2.0, 3.0, 4.0]))
    assert value.tolist() == [[0.0, 4.0], [0.0, 4.0], [2.0, 0.0]]
    unique = sparse_from_triplets(2, 2, np.array([1, 0]), np.array([0, 1]), v[:2])
    assert np.array(ca.Function("f", [v], [unique])([5.0, 6.0, 0.0, 0.0])).tolist() == [[0.0, 6.0], [5.0, 0.0]]
