"""Solving a candidate's problems: the regression problem (mixture fixed), and the joint refinement.

Both end with the regression problem, which must converge: its A_k and M are what the
certificate is checked on.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import ParameterError, SolverError
from cdsp.learn.constant_metric import problem as problems
from cdsp.learn.constant_metric.candidate import Candidate
from cdsp.learn.constant_metric.ipopt import WALL_TIME_STATUS, solve_problem
from cdsp.learn.options import ConstantMetricOptions
from cdsp.learn.training_data import even_subsample

#: Floor of the position covariances' standard deviations in the joint problem [scaled units].
COVARIANCE_STD_FLOOR = 0.01


def feasible_start(a: np.ndarray, gamma: float, margin: float) -> np.ndarray:
    """Shift each A_k by -c I until sym(A_k) <= -(gamma + margin)/2 I: feasible for M = I."""
    out = a.copy()
    d = a.shape[1]
    for k, a_k in enumerate(a):
        top = np.linalg.eigvalsh(0.5 * (a_k + a_k.T)).max()
        out[k] = a_k - max(0.0, top + 0.5 * (gamma + margin) + 1e-2) * np.eye(d)
    return out


def solve_regression(mixture, a0, metric0, z, v, learn_metric: bool, options: ConstantMetricOptions):
    """Solve the regression problem (mixture fixed) from (a0, metric0); return (result, A, M, factor).

    It is always a final solve (of a candidate, or the polish of the joint problem's), so it
    must converge: Maximum_Iterations_Exceeded and the like are a SolverError. A solve that
    reaches its iteration cap is restarted once from its last (A, M) with the slacks recomputed
    from the LMIs: where an LMI is active its slack factor is rank deficient and IPOPT can stall
    a little infeasible (3e-5) at a stationary point; the consistent restart then converges in
    a few iterations. The iterations of both solves are reported.
    """
    gamma, margin = options.gamma, options.margin
    k, d = mixture.n_components, z.shape[1]
    h = mixture.responsibilities(z)
    phi = (h[:, :, None] * z[:, None, :]).reshape(len(z), k * d)
    built = problems.regression_problem(k, d, learn_metric)
    params = built.parameters.pack({"gram": phi.T @ phi / len(z), "cross": phi.T @ v / len(z), "gamma": gamma,
                                    "margin": margin, "ridge": options.ridge})  # fmt: skip
    iterations = 0
    for attempt in range(2):
        start = {"a": a0, "slack": problems.slack_from_lmis(a0, metric0, gamma, margin)}
        if learn_metric:
            start["metric_factor"] = problems.factor_from_metric(metric0)
        result = solve_problem(built, built.variables.pack(start), params, max_iter=options.max_iter)
        iterations += result.iterations
        if result.converged or result.status != "Maximum_Iterations_Exceeded":
            break
        values = built.variables.unpack(result.x)
        a0 = values["a"]
        if learn_metric:
            metric0 = problems.metric_from_factor(values["metric_factor"], d)
    result = dataclasses.replace(result, iterations=iterations)
    if not result.converged:
        raise SolverError(
            f"IPOPT did not solve the {built.name} problem: {result.status} after {result.iterations} iterations",
            status=result.status,
            iterations=result.iterations,
        )
    values = built.variables.unpack(result.x)
    factor = values.get("metric_factor")
    return result, values["a"], problems.metric_from_factor(factor, d), factor


def refine(base, z, v, learn_metric: bool, options: ConstantMetricOptions):
    """The joint problem from ``base``, then the regression problem once more for its mixture.

    IPOPT stops at its iteration cap before the LMIs hold to full accuracy (by design: its
    last iterate is only a warm start); re-solving the cheap, exact regression problem for the
    refined mixture restores them. That final solve must converge, else no candidate.

    Args:
        base: the candidate to start from (``mixture``, ``a``, ``metric``).

    Returns:
        (candidate or None, stage record; ``error`` in it says why there is no candidate).
    """
    k, d = base.mixture.n_components, z.shape[1]
    index = even_subsample(len(z), options.refine_samples)
    built = problems.joint_problem(k, d, len(index), learn_metric)
    x0, lbx = _joint_start(built, base, learn_metric, options)
    params = built.parameters.pack({"z": z[index].T, "v": v[index].T, "gamma": options.gamma,
                                    "margin": options.margin, "ridge": options.ridge})  # fmt: skip
    try:
        result = solve_problem(built, x0, params, lbx=lbx, max_iter=options.refine_iterations)
    except SolverError as exc:
        if exc.status == WALL_TIME_STATUS:
            raise
        return None, {"problem": "joint", "n_components": k, "status": exc.status, "iterations": exc.iterations,
                      "seconds": 0.0, "error": f"joint problem: {exc}"}  # fmt: skip
    if not result.success:
        return None, {"problem": "joint", "n_components": k, "status": result.status, "iterations": result.iterations,
                      "seconds": result.seconds, "error": f"joint problem ended with {result.status}"}  # fmt: skip
    entry = {"problem": "joint", "n_components": k, "status": result.status, "iterations": result.iterations,
             "seconds": result.seconds, "n_samples": int(len(index))}
    values = built.variables.unpack(result.x)
    logits = values["logits"] - values["logits"].max()
    try:
        mixture = GaussianMixture(
            np.exp(logits) / np.exp(logits).sum(), values["means"], problems.covariances_from_entries(values["chol"], d)
        )
    except ParameterError as exc:
        entry["error"] = f"joint problem gave an unusable mixture: {exc}"
        return None, entry
    metric0 = problems.metric_from_factor(values.get("metric_factor"), d)
    a0 = values["a"] if learn_metric else feasible_start(values["a"], options.gamma, options.margin)
    try:
        polish, a, metric, _ = solve_regression(mixture, a0, metric0, z, v, learn_metric, options)
    except SolverError as exc:
        if exc.status == WALL_TIME_STATUS:
            raise
        entry.update(polish_status=exc.status, polish_iterations=exc.iterations, error=f"polish: {exc}")
        return None, entry
    entry["seconds"] += polish.seconds
    entry.update(polish_status=polish.status, polish_iterations=polish.iterations)
    cand = Candidate(f"joint K={k}", mixture, a, metric, lmi_max_eigenvalue(a, metric, options.gamma),
                     polish.status, result.iterations + polish.iterations)  # fmt: skip
    entry["lmi_max_eig"] = cand.worst
    return cand, entry


def _joint_start(built, base, learn_metric: bool, options: ConstantMetricOptions):
    """The joint problem's start (``base``'s parameters) and its lower bounds (the covariance floor)."""
    d = base.mixture.dim
    start = {
        "logits": np.log(base.mixture.priors + 1e-12),
        "means": base.mixture.means,
        "chol": problems.cholesky_entries(base.mixture.covariances),
        "a": base.a,
        "slack": problems.slack_from_lmis(base.a, base.metric, options.gamma, options.margin),
    }
    if learn_metric:
        start["metric_factor"] = problems.factor_from_metric(base.metric)
    x0 = built.variables.pack(start)
    lbx = np.full(built.variables.size, -np.inf)
    chol = built.variables.slices()["chol"]
    lbx[chol] = np.where(np.tile(problems.log_diagonal_mask(d), base.mixture.n_components),
                         np.log(COVARIANCE_STD_FLOOR), -np.inf)  # fmt: skip
    x0[chol] = np.maximum(x0[chol], lbx[chol] + 1e-6)
    return x0, lbx
