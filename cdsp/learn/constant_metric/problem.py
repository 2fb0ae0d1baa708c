"""The constant-metric learning problems, written symbolically in CasADi (solved by ipopt.py).

Both problems are posed in goal-centred, scaled coordinates ``z = (x - x*) / L`` and time
``tau = t / T``, where the goal is the origin, so ``b_k = -A_k x*`` is enforced by substitution
(``b_k = 0``) and the field is ``zdot = sum_k h_k(z) A_k z``.

The matrix inequalities ``A_k^T M + M A_k + gamma M <= 0`` are made smooth with lower-triangular
slack factors (docs/design.md#learning-a-constant-metric-field)::

    -(A_k^T M + M A_k + gamma M) - margin * I  =  S_k S_k^T          (equalities)

and the metric is ``M = L L^T + eps I`` with ``trace(M) = d`` (the inequalities are
homogeneous in M; fixing the trace removes that redundant direction). With
``metric="identity"`` M is the constant identity (SEDS).

Two problems, solved one after the other (see :mod:`cdsp.learn.constant_metric.search`):

- :func:`regression_problem`: the mixture (hence every h_k) fixed at its EM value, decision
  variables A_k, M and the slacks. The mean squared velocity error is then a quadratic form
  in the A_k whose Gram matrix is computed once from all samples, so the problem size does
  not grow with the data: it solves in tens of milliseconds and gives a feasible start.
- :func:`joint_problem`: priors (softmax logits), means, covariances (Cholesky factors with a
  floored log-diagonal), A_k, M and slacks together, with the objective evaluated on a
  subsample of the data. Written with vectorised MX operations (one MX node per operation on
  all samples) so that the exact Hessian is built in a fraction of a second and is cheap to
  evaluate; expressions mapped per sample take ~10 s to differentiate (measured; see
  docs/design.md#learning-a-constant-metric-field).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
from collections.abc import Mapping

import casadi as ca
import numpy as np

#: eps in M = L L^T + eps I (in the trace-d normalisation): bounds cond(M) by about d / eps.
METRIC_FLOOR = 1e-3


def _tril_indices(d: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(d) for j in range(i + 1)]


def _lower_triangular(entries, d: int, zeros):
    """A lower-triangular d x d matrix filled row by row from ``entries``."""
    out = zeros(d, d)
    for idx, (i, j) in enumerate(_tril_indices(d)):
        out[i, j] = entries[idx]
    return out


@dataclasses.dataclass(frozen=True)
class Layout:
    """Named blocks of a flat CasADi vector: pack numpy values into it, unpack them out."""

    blocks: tuple[tuple[str, tuple[int, ...]], ...]

    @property
    def size(self) -> int:
        return sum(math.prod(shape) for _, shape in self.blocks)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, shape in self.blocks:
            n = math.prod(shape)
            out[name] = slice(start, start + n)
            start += n
        return out

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        flat = np.zeros(self.size)
        for name, sl in self.slices().items():
            shape = dict(self.blocks)[name]
            flat[sl] = np.asarray(values[name], dtype=np.float64).reshape(shape).ravel()
        return flat

    def unpack(self, flat) -> dict[str, np.ndarray]:
        flat = np.asarray(flat, dtype=np.float64).ravel()
        shapes = dict(self.blocks)
        return {name: flat[sl].reshape(shapes[name]).copy() for name, sl in self.slices().items()}

    def split(self, symbol) -> dict:
        """The blocks of a CasADi column vector (each block stays a column, row-major order)."""
        return {name: symbol[sl.start : sl.stop] for name, sl in self.slices().items()}


def _matrix_from_rows(column, rows: int, cols: int):
    """Row-major reshape of a CasADi column (CasADi's own reshape is column-major)."""
    return ca.reshape(column, cols, rows).T


def _contraction_constraints(a_list, metric, slack, gamma, margin, d, zeros, eye):
    """Residuals of the smooth LMIs: lower triangles of -(A^T M + M A + gamma M) - margin I - S S^T."""
    residuals = []
    for k, a_k in enumerate(a_list):
        s_k = _lower_triangular(slack[k * len(_tril_indices(d)) : (k + 1) * len(_tril_indices(d))], d, zeros)
        r = -(a_k.T @ metric + metric @ a_k + gamma * metric) - margin * eye(d) - s_k @ s_k.T
        residuals += [r[i, j] for i, j in _tril_indices(d)]
    return residuals


def _metric_expression(lm, d: int, learn_metric: bool, zeros, eye):
    if not learn_metric:
        return eye(d)
    factor = _lower_triangular(lm, d, zeros)
    return factor @ factor.T + METRIC_FLOOR * eye(d)


def _metric_constraints(a_list, xv: dict, pv: dict, d: int, learn_metric: bool, symbolic) -> list:
    """All equality constraints of a problem: the smooth LMIs, and trace(M) = d when M is learned.

    ``symbolic`` is ``ca.SX`` or ``ca.MX``, matching the problem's variables.
    """
    metric = _metric_expression(xv.get("metric_factor"), d, learn_metric, symbolic, symbolic.eye)
    g = _contraction_constraints(a_list, metric, xv["slack"], pv["gamma"], pv["margin"], d, symbolic, symbolic.eye)
    if learn_metric:
        g.append(ca.trace(metric) - d)
    return g


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity: solvers are cached per problem
class BuiltProblem:
    """A CasADi NLP ready for :func:`cdsp.learn.constant_metric.ipopt.solve_problem`.

    Attributes:
        name: what it is (used in messages).
        nlp: the ``{"x", "p", "f", "g"}`` dictionary handed to ``nlpsol``.
        variables: layout of ``x``.
        parameters: layout of ``p``.
        n_constraints: size of ``g``.
        lbg, ubg: bounds ``lbg <= g <= ubg``; None means every constraint is an equality ``g = 0``.
        solver_options: derivative functions written by hand (``nlpsol``'s ``jac_g``, ``hess_lag``)
            in place of CasADi's automatic ones; read-only.
    """

    name: str
    nlp: dict
    variables: Layout
    parameters: Layout
    n_constraints: int
    lbg: np.ndarray | None = None
    ubg: np.ndarray | None = None
    solver_options: Mapping[str, ca.Function] = dataclasses.field(default_factory=lambda: types.MappingProxyType({}))


@functools.lru_cache(maxsize=32)
def regression_problem(n_components: int, dim: int, learn_metric: bool) -> BuiltProblem:
    """A_k, M and slacks with the mixture fixed; objective a precomputed quadratic form.

    With h fixed, ``f_i = sum_k A_k (h_ik z_i)``: row r of f_i is ``theta_r . phi_i`` with
    ``theta_r`` the r-th rows of all A_k stacked and ``phi_i = [h_i1 z_i; ...; h_iK z_i]``, so
    ``mean_i |f_i - v_i|^2 = sum_r theta_r^T G theta_r - 2 theta_r^T g_r + const`` with
    ``G = Phi^T Phi / n`` and ``g_r = Phi^T v_r / n`` (parameters "gram" and "cross").
    """
    k, d = n_components, dim
    nt = len(_tril_indices(d))
    blocks = [("a", (k, d, d))]
    if learn_metric:
        blocks.append(("metric_factor", (nt,)))
    blocks.append(("slack", (k * nt,)))
    variables = Layout(tuple(blocks))
    parameters = Layout(
        (("gram", (k * d, k * d)), ("cross", (k * d, d)), ("gamma", (1,)), ("margin", (1,)), ("ridge", (1,)))
    )
    x = ca.SX.sym("x", variables.size)
    p = ca.SX.sym("p", parameters.size)
    xv, pv = variables.split(x), parameters.split(p)
    a_list = [_matrix_from_rows(xv["a"][i * d * d : (i + 1) * d * d], d, d) for i in range(k)]
    gram = _matrix_from_rows(pv["gram"], k * d, k * d)
    cross = _matrix_from_rows(pv["cross"], k * d, d)
    objective = 0
    for r in range(d):
        theta = ca.vertcat(*[a_k[r, :].T for a_k in a_list])
        objective += theta.T @ gram @ theta - 2 * theta.T @ cross[:, r]
    objective += pv["ridge"] * ca.sumsqr(xv["a"])
    g = _metric_constraints(a_list, xv, pv, d, learn_metric, ca.SX)
    nlp = {"x": x, "p": p, "f": objective, "g": ca.vertcat(*g)}
    return BuiltProblem("regression (mixture fixed)", nlp, variables, parameters, len(g))


@functools.lru_cache(maxsize=32)
def joint_problem(n_components: int, dim: int, n_samples: int, learn_metric: bool) -> BuiltProblem:
    """Priors, means, covariances, A_k, M and slacks together; objective on ``n_samples`` points.

    Covariances are ``Sigma_k = C_k C_k^T`` with C_k lower triangular and its diagonal
    ``exp(log_diag)``; a lower bound on ``log_diag`` (set by the fitter through variable
    bounds) is the floor that stops components from collapsing onto single samples.
    """
    k, d, n = n_components, dim, n_samples
    nt = len(_tril_indices(d))
    blocks = [("logits", (k,)), ("means", (k, d)), ("chol", (k, nt)), ("a", (k, d, d))]
    if learn_metric:
        blocks.append(("metric_factor", (nt,)))
    blocks.append(("slack", (k * nt,)))
    variables = Layout(tuple(blocks))
    parameters = Layout(
        (("z", (d, n)), ("v", (d, n)), ("gamma", (1,)), ("margin", (1,)), ("ridge", (1,)))
    )
    x = ca.MX.sym("x", variables.size)
    p = ca.MX.sym("p", parameters.size)
    xv, pv = variables.split(x), parameters.split(p)
    z = _matrix_from_rows(pv["z"], d, n)
    v = _matrix_from_rows(pv["v"], d, n)
    diag_index = [idx for idx, (i, j) in enumerate(_tril_indices(d)) if i == j]
    a_list = [_matrix_from_rows(xv["a"][i * d * d : (i + 1) * d * d], d, d) for i in range(k)]
    log_weights = []
    for c in range(k):
        chol = xv["chol"][c * nt : (c + 1) * nt]
        mean = xv["means"][c * d : (c + 1) * d]
        # Forward substitution y = C^{-1} (z - mu), vectorised over the n samples.
        rows = []
        for i in range(d):
            acc = z[i, :] - mean[i]
            for j in range(i):
                acc = acc - chol[_tril_indices(d).index((i, j))] * rows[j]
            rows.append(acc / ca.exp(chol[diag_index[i]]))
        quad = sum(r**2 for r in rows)
        log_det_half = sum(chol[idx] for idx in diag_index)
        log_weights.append(xv["logits"][c] - 0.5 * quad - log_det_half)
    velocity = mixture_velocity(log_weights, a_list, z)
    objective = ca.sumsqr(velocity - v) / n + pv["ridge"] * ca.sumsqr(xv["a"])
    g = _metric_constraints(a_list, xv, pv, d, learn_metric, ca.MX)
    nlp = {"x": x, "p": p, "f": objective, "g": ca.vertcat(*g)}
    return BuiltProblem("joint (mixture, A_k and metric)", nlp, variables, parameters, len(g))


def responsibilities(log_weights: list) -> list:
    """The softmax ``h_k`` (1, n) of per-column log weights (1, n), shifted by each column's largest: no exponent overflows."""
    shift = log_weights[0]
    for w in log_weights[1:]:
        shift = ca.fmax(shift, w)
    weights = [ca.exp(w - shift) for w in log_weights]
    total = sum(weights)
    return [w / total for w in weights]


def mixture_velocity(log_weights: list, a_list: list, z, offsets: list | None = None):
    """``sum_k h_k (A_k z + b_k)`` for the columns of ``z`` (d, n), ``h`` the :func:`responsibilities` of the log weights.

    ``offsets``: the ``b_k`` as (d, n) columns, or None for none (the certified fields' equilibrium at 0).
    """
    d = z.shape[0]
    velocity = 0
    for c, (h, a_k) in enumerate(zip(responsibilities(log_weights), a_list, strict=True)):
        velocity = velocity + ca.repmat(h, d, 1) * (a_k @ z if offsets is None else a_k @ z + offsets[c])
    return velocity


def metric_from_factor(factor_entries: np.ndarray | None, dim: int) -> np.ndarray:
    """Numeric M from the decision variables (identity when the metric is not learned)."""
    if factor_entries is None:
        return np.eye(dim)
    factor = np.zeros((dim, dim))
    for idx, (i, j) in enumerate(_tril_indices(dim)):
        factor[i, j] = factor_entries[idx]
    return factor @ factor.T + METRIC_FLOOR * np.eye(dim)


def factor_from_metric(metric: np.ndarray) -> np.ndarray:
    """Decision-variable entries of L such that L L^T + eps I = M (for a warm start).

    A solved metric may sit on the floor eps I, so M - eps I is only semi-definite (or, by
    rounding, slightly indefinite): its eigenvalues are lifted to a tiny positive value first.
    """
    d = metric.shape[0]
    values, vectors = np.linalg.eigh(0.5 * (metric + metric.T) - METRIC_FLOOR * np.eye(d))
    factor = np.linalg.cholesky((vectors * np.maximum(values, 1e-10)) @ vectors.T)
    return np.array([factor[i, j] for i, j in _tril_indices(d)])


def slack_from_lmis(a: np.ndarray, metric: np.ndarray, gamma: float, margin: float) -> np.ndarray:
    """Slack entries S_k for a start point; where an LMI is violated use a small PD stand-in."""
    d = metric.shape[0]
    out = []
    for a_k in a:
        n_k = -(a_k.T @ metric + metric @ a_k + gamma * metric) - margin * np.eye(d)
        n_k = 0.5 * (n_k + n_k.T)
        eig, vec = np.linalg.eigh(n_k)
        n_k = (vec * np.maximum(eig, 1e-6)) @ vec.T
        s_k = np.linalg.cholesky(n_k)
        out += [s_k[i, j] for i, j in _tril_indices(d)]
    return np.array(out)


def cholesky_entries(covariances: np.ndarray) -> np.ndarray:
    """(K, nt) joint-problem entries of each covariance: log-diagonal, plain off-diagonal."""
    d = covariances.shape[1]
    out = []
    for cov in covariances:
        c = np.linalg.cholesky(cov)
        out.append([math.log(c[i, j]) if i == j else c[i, j] for i, j in _tril_indices(d)])
    return np.array(out)


def covariances_from_entries(entries: np.ndarray, dim: int) -> np.ndarray:
    """Inverse of :func:`cholesky_entries`."""
    out = []
    for row in entries:
        c = np.zeros((dim, dim))
        for idx, (i, j) in enumerate(_tril_indices(dim)):
            c[i, j] = math.exp(row[idx]) if i == j else row[idx]
        out.append(c @ c.T)
    return np.array(out)


def log_diagonal_mask(dim: int) -> np.ndarray:
    """Which entries of a row of :func:`cholesky_entries` are log-diagonals (bounded below)."""
    return np.array([i == j for i, j in _tril_indices(dim)])
