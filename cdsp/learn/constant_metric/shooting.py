"""The trajectory problem: A_k and M refitted to what the benchmarks measure, the reproductions.

The regression and joint problems minimise the velocity error at the samples; a reproduction
then compounds every small error along the way, which is what the swept error area measures. The
trajectory problem keeps the mixture (hence every h_k) of a certified candidate fixed and
refits A_k, M and the slacks by **multiple shooting**: node states ``Z_p,i`` of a reproduction from
each training path's start are decision variables, tied by the equalities

    Z_p,i+1 = E(Z_p,i)        (``substeps`` explicit Euler steps of the field, the rollout's own integrator)

and the objective is ``trajectory_weight * mean |Z_p,i - path_p(t_i)|^2 + mean |f(z) - v|^2``: the
time-aligned distance of the reproduction to the demonstration at the nodes, plus the velocity
error as a regulariser (a quadratic form, as in the regression problem). The smooth LMIs are the
same equalities as in the other problems, so the result is certified like any candidate, and is
checked like any candidate before it competes.

Every Euler step of every node is one vectorised MX operation over all nodes at once (the nodes
are free variables, not a chain of expressions), so the NLP stays small: ``d * P * N`` node
variables and as many equalities, a sparse exact Hessian. IPOPT gets that Hessian and the
constraints' Jacobian from :mod:`cdsp.learn.constant_metric.shooting_derivatives`, which writes them
out by their structure: CasADi's own need a sweep through all nodes per entry of the A_k.
"""

from __future__ import annotations

import functools
import types

import casadi as ca
import numpy as np

from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import SolverError
from cdsp.learn.constant_metric import problem as problems
from cdsp.learn.constant_metric.candidate import Candidate
from cdsp.learn.constant_metric.ipopt import WALL_TIME_STATUS, solve_problem
from cdsp.learn.constant_metric.shooting_derivatives import (
    euler_derivatives,
    sparse_from_triplets,
)
from cdsp.learn.options import ConstantMetricOptions
from cdsp.learn.scoring import MixtureField
from cdsp.learn.training_data import TrainingData


@functools.lru_cache(maxsize=16)
def trajectory_problem(n_components: int, dim: int, n_columns: int, substeps: int, learn_metric: bool):
    """The NLP of the module docstring for ``n_columns = P * N`` shooting intervals (all paths' nodes).

    Its constraints' Jacobian and its Lagrangian's Hessian are written out by their structure
    (:mod:`cdsp.learn.constant_metric.shooting_derivatives`) and handed to IPOPT with the problem.
    """
    k, d, n = n_components, dim, n_columns
    nt = len(problems._tril_indices(d))
    blocks = [("a", (k, d, d))]
    if learn_metric:
        blocks.append(("metric_factor", (nt,)))
    blocks += [("slack", (k * nt,)), ("nodes", (d, n))]
    variables = problems.Layout(tuple(blocks))
    parameters = problems.Layout((
        ("gram", (k * d, k * d)), ("cross", (k * d, d)), ("gamma", (1,)), ("margin", (1,)), ("ridge", (1,)),
        ("means", (k, d)), ("precisions", (k, d, d)), ("log_weights", (k,)),
        ("first", (d, n)), ("is_first", (1, n)), ("targets", (d, n)), ("dt", (1, n)), ("weight", (1,)),
    ))  # fmt: skip
    x = ca.MX.sym("x", variables.size)
    p = ca.MX.sym("p", parameters.size)
    terms = _Terms(x, p, variables, parameters, k, d, n, learn_metric, ca.MX)
    state = terms.start
    for _ in range(substeps):
        state = state + ca.repmat(terms.step / substeps, d, 1) * _field(state, terms.a_list, terms.means,
                                                                      terms.precisions, terms.log_weights)
    g = ca.vertcat(*terms.lmis, ca.vec(state - terms.nodes))
    nlp = {"x": x, "p": p, "f": terms.objective, "g": g}
    derivatives = _derivatives(x, p, g, terms, variables, parameters, k, d, n, substeps, learn_metric)
    return problems.BuiltProblem("trajectory (multiple shooting, mixture fixed)", nlp, variables, parameters,
                                 len(terms.lmis) + d * n, solver_options=derivatives)  # fmt: skip


class _Terms:
    """The trajectory problem's parts in CasADi ``symbolic`` (MX for the NLP, SX for the small parts' derivatives)."""

    def __init__(self, x, p, variables, parameters, k, d, n, learn_metric, symbolic):
        xv, pv = variables.split(x), parameters.split(p)
        self.a_list = [problems._matrix_from_rows(xv["a"][i * d * d : (i + 1) * d * d], d, d) for i in range(k)]
        self.nodes = problems._matrix_from_rows(xv["nodes"], d, n)
        # The state each interval starts from: the path's start for a path's first interval, else the previous node.
        shifted = ca.horzcat(symbolic.zeros(d, 1), self.nodes[:, : n - 1])
        is_first = problems._matrix_from_rows(pv["is_first"], 1, n)
        self.not_first = 1 - is_first
        self.start = (ca.repmat(is_first, d, 1) * problems._matrix_from_rows(pv["first"], d, n)
                      + ca.repmat(self.not_first, d, 1) * shifted)  # fmt: skip
        self.step = problems._matrix_from_rows(pv["dt"], 1, n)  # each interval's length (substeps of it per step)
        self.means = problems._matrix_from_rows(pv["means"], k, d)
        self.precisions = [problems._matrix_from_rows(pv["precisions"][c * d * d : (c + 1) * d * d], d, d)
                           for c in range(k)]  # fmt: skip
        self.log_weights = pv["log_weights"]
        targets = problems._matrix_from_rows(pv["targets"], d, n)
        gram = problems._matrix_from_rows(pv["gram"], k * d, k * d)
        cross = problems._matrix_from_rows(pv["cross"], k * d, d)
        objective = pv["weight"] * ca.sumsqr(self.nodes - targets) / n + pv["ridge"] * ca.sumsqr(xv["a"])
        for r in range(d):
            theta = ca.vertcat(*[a_k[r, :].T for a_k in self.a_list])
            objective += theta.T @ gram @ theta - 2 * theta.T @ cross[:, r]
        self.objective = objective
        self.lmis = problems._metric_constraints(self.a_list, xv, pv, d, learn_metric, symbolic)


def _derivatives(x, p, g, terms: _Terms, variables, parameters, k, d, n, substeps, learn_metric) -> types.MappingProxyType:
    """``nlpsol``'s ``jac_g`` and ``hess_lag`` for the problem: the small parts by CasADi, the shooting by structure.

    The objective and the LMIs involve few variables each, so CasADi differentiates them (in SX);
    the shooting equalities, where its colouring needs a sweep per entry of the A_k, by
    :func:`~cdsp.learn.constant_metric.shooting_derivatives.euler_derivatives`.
    """
    nx, n_lmi, nth = variables.size, len(terms.lmis), k * d * d
    xs, ps = ca.SX.sym("x", nx), ca.SX.sym("p", parameters.size)
    small = _Terms(xs, ps, variables, parameters, k, d, n, learn_metric, ca.SX)
    lam_fs, lam_lmis = ca.SX.sym("lam_f"), ca.SX.sym("lam_lmi", n_lmi)
    lmis = ca.vertcat(*small.lmis)
    small_hessian = ca.Function("trajectory_small_hessian", [xs, ps, lam_fs, lam_lmis],
                                [ca.triu(ca.hessian(lam_fs * small.objective + ca.dot(lam_lmis, lmis), xs)[0])])
    small_jacobian = ca.Function("trajectory_small_jacobian", [xs, ps], [ca.jacobian(lmis, xs)])
    offsets = variables.slices()
    a0, node0 = offsets["a"].start, offsets["nodes"].start
    assert a0 == 0 and offsets["nodes"].stop == nx, "the blocks below assume x = [A_k, metric, slacks, nodes]"
    step = terms.step / substeps
    model = (terms.a_list, terms.means, terms.precisions, terms.log_weights)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_lmi + d * n)
    shoot = euler_derivatives(terms.start, step, *model, substeps, ca.reshape(lam_g[n_lmi:], d, n))
    follows = terms.not_first  # s_i = Z_{i-1} where interval i is not a path's first

    def to_previous(values, order: int):  # (rows, n) per interval -> per node: interval i's start is node i - 1
        # s_i = is_first * first + follows * Z_{i-1}: d s_i / d Z_{i-1} = follows, once per derivative order
        masked = values
        for _ in range(order):
            masked = masked * ca.repmat(follows, values.shape[0], 1)
        return ca.horzcat(masked[:, 1:], ca.MX.zeros(values.shape[0], 1))

    theta_nodes = ca.horzcat(*[to_previous(shoot["hess_theta_start"][q], 1) for q in range(d)])
    node_blocks = [[ca.diag(to_previous(shoot["hess_start"][q][pp], 2).T) if q <= pp else ca.MX(n, n)
                    for pp in range(d)] for q in range(d)]  # fmt: skip
    n_between = node0 - nth  # the metric factor and the slacks, which the shooting does not involve
    hessian = ca.blockcat([
        [ca.triu(shoot["hess_theta"]), ca.MX(nth, n_between), theta_nodes],
        [ca.MX(n_between, nth), ca.MX(n_between, n_between), ca.MX(n_between, d * n)],
        [ca.MX(d * n, nth), ca.MX(d * n, n_between), ca.blockcat(node_blocks)],
    ])  # fmt: skip
    hessian = small_hessian(x, p, lam_f, lam_g[:n_lmi]) + hessian
    first = euler_derivatives(terms.start, step, *model, substeps)
    rows, cols, values = [], [], []
    i, t = np.repeat(np.arange(n), nth), np.tile(np.arange(nth), n)
    for r in range(d):
        rows.append(r + d * i)
        cols.append(a0 + t)
        values.append(ca.vec(first["theta"][r]))
        rows.append(r + d * np.arange(n))
        cols.append(node0 + r * n + np.arange(n))
        values.append(-ca.MX.ones(n, 1))
        for q in range(d):
            rows.append(r + d * np.arange(1, n))
            cols.append(node0 + q * n + np.arange(n - 1))
            values.append(ca.vec((first["start"][r][q] * follows)[:, 1:]))  # (n - 1, 1), also for n = 1
    shooting_jacobian = sparse_from_triplets(d * n, nx, np.concatenate(rows), np.concatenate(cols), ca.vertcat(*values))
    jacobian = ca.vertcat(small_jacobian(x, p), shooting_jacobian)
    return types.MappingProxyType({
        "jac_g": ca.Function("trajectory_jac_g", [x, p], [g, jacobian], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("trajectory_hess_lag", [x, p, lam_f, lam_g], [hessian],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    })


def _field(state, a_list, means, precisions, log_weights):
    """``sum_k h_k(z) A_k z`` for the columns of ``state`` (d, n), the responsibilities from fixed Gaussians."""
    logs = []
    for c, precision in enumerate(precisions):
        offset = state - ca.repmat(means[c, :].T, 1, state.shape[1])
        logs.append(log_weights[c] - 0.5 * ca.sum1(offset * (precision @ offset)))
    return problems.mixture_velocity(logs, a_list, state)


def shooting_targets(data: TrainingData, n_nodes: int):
    """The node targets of every training path: ``n_nodes`` instants evenly over each path (after its start).

    Returns:
        (first (d, P N): each column's path start, is_first (P N,), targets (d, P N), dt (P N,): each
        interval's length in scaled time).
    """
    first, is_first, targets, dts = [], [], [], []
    for path, dt in zip(data.paths, data.dts, strict=True):
        m = len(path) - 1
        at = np.linspace(0.0, m, n_nodes + 1)[1:]
        target = np.column_stack([np.interp(at, np.arange(m + 1), path[:, i]) for i in range(path.shape[1])])
        first.append(np.repeat(path[:1], n_nodes, axis=0))
        flags = np.zeros(n_nodes)
        flags[0] = 1.0
        is_first.append(flags)
        targets.append(target)
        dts.append(np.full(n_nodes, dt * m / n_nodes))
    return np.vstack(first).T, np.concatenate(is_first), np.vstack(targets).T, np.concatenate(dts)


def refit_trajectories(base: Candidate, data: TrainingData, learn_metric: bool, options: ConstantMetricOptions):
    """The trajectory problem from ``base`` (mixture kept); a candidate and its stage record, or None and why.

    Returns:
        (candidate or None, stage record; ``error`` in it says why there is no candidate).
    """
    mixture: GaussianMixture = base.mixture
    k, d = mixture.n_components, data.dim
    n_nodes, substeps = options.trajectory_nodes, options.trajectory_substeps
    first, is_first, targets, dt = shooting_targets(data, n_nodes)
    built = trajectory_problem(k, d, first.shape[1], substeps, learn_metric)
    h = mixture.responsibilities(data.z)
    phi = (h[:, :, None] * data.z[:, None, :]).reshape(len(data.z), k * d)
    precisions = np.linalg.inv(mixture.covariances)
    log_weights = np.log(mixture.priors) - 0.5 * np.linalg.slogdet(mixture.covariances)[1]
    params = built.parameters.pack({
        "gram": phi.T @ phi / len(data.z), "cross": phi.T @ data.v / len(data.z), "gamma": options.gamma,
        "margin": options.margin, "ridge": options.ridge, "means": mixture.means, "precisions": precisions,
        "log_weights": log_weights, "first": first, "is_first": is_first[None, :], "targets": targets,
        "dt": dt[None, :], "weight": options.trajectory_weight,
    })  # fmt: skip
    start = {"a": base.a, "slack": problems.slack_from_lmis(base.a, base.metric, options.gamma, options.margin),
             "nodes": _euler_nodes(MixtureField(mixture, base.a), first, is_first, dt, substeps)}  # fmt: skip
    if learn_metric:
        start["metric_factor"] = problems.factor_from_metric(base.metric)
    entry = {"problem": "trajectory", "n_components": k, "n_nodes": int(first.shape[1]), "substeps": substeps}
    try:
        result = solve_problem(built, built.variables.pack(start), params, max_iter=options.trajectory_iterations)
    except SolverError as exc:
        if exc.status == WALL_TIME_STATUS:
            raise
        entry.update(status=exc.status, iterations=exc.iterations, seconds=0.0, error=f"trajectory problem: {exc}")
        return None, entry
    entry.update(status=result.status, iterations=result.iterations, seconds=result.seconds)
    # A solve capped in iterations still gives usable A_k and M: the candidate is checked like any
    # other (the certificate on its own numbers), and competes by its reproductions.
    if not result.success:
        entry["error"] = f"trajectory problem ended with {result.status}"
        return None, entry
    values = built.variables.unpack(result.x)
    metric = problems.metric_from_factor(values.get("metric_factor"), d)
    cand = Candidate(f"trajectory K={k}", mixture, values["a"], metric, lmi_max_eigenvalue(values["a"], metric, options.gamma),
                     result.status, result.iterations)  # fmt: skip
    entry["lmi_max_eig"] = cand.worst
    return cand, entry


def _euler_nodes(field: MixtureField, first, is_first, dt, substeps: int) -> np.ndarray:
    """The nodes of the start candidate's own reproductions (a consistent warm start), shape (d, P N).

    All paths are integrated together: the columns of one path are consecutive, each path has
    the same number of nodes.
    """
    starts = np.flatnonzero(is_first)
    n_nodes = first.shape[1] // len(starts)
    state = first[:, starts].T  # (P, d)
    step = (dt[starts] / substeps)[:, None]
    nodes = np.empty((len(starts), n_nodes, first.shape[0]))
    for i in range(n_nodes):
        for _ in range(substeps):
            state = state + step * field.velocity(state)
        nodes[:, i] = state
    return nodes.reshape(-1, first.shape[0]).T
