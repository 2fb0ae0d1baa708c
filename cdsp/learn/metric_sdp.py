"""The metric of a fixed field as a convex problem: the pointwise condition is linear in the M_j.

For a fixed field ``f(z) = sum_k h_k(z) A_k z`` (virtual-system Jacobian ``J = sum_k h_k A_k``)
and a metric ``M(z) = sum_j w_j(z) M_j`` with fixed weights w_j, the condition of DESIGN.md
section 2 at a state z,

    Q(z) = J^T M + M J + Mdot + gamma M,   Mdot = sum_j (grad w_j . f) M_j,

is ``Q(z) = sum_j [w_j (J^T M_j + M_j J) + (gamma w_j + grad w_j . f) M_j]``: linear in the
M_j. So "find M_j >= eps I with ``Q(z_i) <= -t I`` at sample states z_i, t as large as
possible" is a semidefinite program (a small one: d(d+1)/2 unknowns per M_j, one d x d cone
per state). It is solved here with Clarabel's own API (an interior-point conic solver): the
problem is assembled directly as Clarabel's ``A x + s = b`` data, because a modelling layer
(cvxpy) would spend longer canonicalising a few hundred small cones than Clarabel spends
solving them.

Normalisation: the condition is homogeneous in the M_j, so ``sum_j trace(M_j) = Km d`` (the mean
metric has trace d, like I); with it the largest t is well defined and scale-free.

A finite sample of states certifies nothing between them, hence :func:`fit_metric` exchanges
states: after each solve it evaluates the condition on a denser pool and adds the worst pool
states to the sample. The certificate itself is still the independent dense grid check of
:func:`cdsp.contraction.verify_pointwise_condition`, done by the caller.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from cdsp.contraction import pointwise_max_eigenvalues, responsibilities_and_gradients


def _symmetric_basis(d: int) -> np.ndarray:
    """The symmetric matrices E_p (upper-triangle entries, row-major), shape (d(d+1)/2, d, d)."""
    basis = []
    for i in range(d):
        for j in range(i, d):
            e = np.zeros((d, d))
            e[i, j] = e[j, i] = 1.0
            basis.append(e)
    return np.array(basis)


def _svec_index(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clarabel's PSD-triangle vectorisation: upper triangle column by column, off-diagonals x sqrt 2."""
    rows, cols, scale = [], [], []
    for j in range(d):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
            scale.append(1.0 if i == j else np.sqrt(2.0))
    return np.array(rows), np.array(cols), np.array(scale)


def svec(matrices: np.ndarray) -> np.ndarray:
    """Clarabel's vectorisation of symmetric matrices (..., d, d) -> (..., d(d+1)/2)."""
    rows, cols, scale = _svec_index(matrices.shape[-1])
    return matrices[..., rows, cols] * scale


def condition_operator(z: np.ndarray, mixture, a: np.ndarray, metric_mixture, gamma: float) -> np.ndarray:
    """The linear map from the metric parameters to the condition matrices at states z.

    Args:
        z: shape (n, d), scaled goal-centred states.
        mixture: the field's mixture (weights h_k of J).
        a: shape (K, d, d), the field's matrices.
        metric_mixture: weights w_j of M(z), Km components.
        gamma: contraction rate (scaled time).

    Returns:
        shape (n, Km * P, d, d) with P = d(d+1)/2: ``Q(z_i) = sum_c m_c out[i, c]`` where m holds the
        upper-triangle entries of M_1, ..., M_Km (:func:`metrics_from_vector`).
    """
    d = z.shape[1]
    h = mixture.responsibilities(z)
    w, grad_w = responsibilities_and_gradients(metric_mixture, z)
    jac = np.einsum("nk,kij->nij", h, a)
    f = np.einsum("nij,nj->ni", jac, z)
    rate = gamma * w + np.einsum("nkd,nd->nk", grad_w, f)  # (n, Km)
    basis = _symmetric_basis(d)  # (P, d, d)
    ej = np.einsum("pij,njk->npik", basis, jac)  # E_p J
    sym = ej + np.swapaxes(ej, 2, 3)  # J^T E_p + E_p J
    out = w[:, :, None, None, None] * sym[:, None] + rate[:, :, None, None, None] * basis[None, None]
    return out.reshape(len(z), -1, d, d)


def metrics_from_vector(m: np.ndarray, n_metrics: int, d: int) -> np.ndarray:
    """The M_j from their stacked upper-triangle entries, shape (Km, d, d)."""
    basis = _symmetric_basis(d)
    return np.einsum("jp,pab->jab", np.asarray(m).reshape(n_metrics, len(basis)), basis)


@dataclasses.dataclass
class MetricSolution:
    """Result of :func:`solve_metric_sdp`.

    Attributes:
        metrics: shape (Km, d, d), the M_j (None when the solver failed).
        slack: the largest t with ``Q(z_i) <= -t I`` at the sample states (-inf on failure).
        status: Clarabel's status string.
        seconds: solve time [s].
    """

    metrics: np.ndarray | None
    slack: float
    status: str
    seconds: float


def solve_metric_sdp(operator: np.ndarray, n_metrics: int, d: int, min_eigenvalue: float = 1e-2,
                     spread: tuple[float, float] | None = None) -> MetricSolution:  # fmt: skip
    """Maximise t subject to ``Q(z_i) <= -t I``, ``M_j >= min_eigenvalue I``, ``sum_j tr M_j = Km d``.

    With ``spread = (floor, cap)`` instead: one slack t_i per state, ``floor <= t_i <= cap``,
    maximise their mean (every state pushed inside, not only the worst: room for the next
    field step); ``slack`` is then the least t_i.

    Args:
        operator: from :func:`condition_operator`, shape (n, Km P, d, d).
        n_metrics: Km.
        d: dimension.
        min_eigenvalue: the lower bound on each M_j (uniform positive definiteness).

    Returns:
        the :class:`MetricSolution`; ``slack > 0`` means the condition holds with that margin at the states.
    """
    import clarabel
    from scipy import sparse

    n, n_params = operator.shape[:2]
    basis = _symmetric_basis(d)
    n_basis = len(basis)
    s_dim = d * (d + 1) // 2
    eye = svec(np.eye(d))
    n_slack = 1 if spread is None else n
    n_x = n_params + n_slack
    # x = [m, t].  Condition cones: s = -(Q_i(m) + t_i I) in PSD  <=>  A x = svec(Q_i(m) + t_i I), b = 0.
    a_cond = np.zeros((n, s_dim, n_x))
    a_cond[:, :, :n_params] = np.swapaxes(svec(operator), 1, 2)
    a_cond[np.arange(n), :, n_params + (np.arange(n) if spread is not None else 0)] = eye
    a_cond = a_cond.reshape(n * s_dim, n_x)
    # Lower bounds: s = M_j(m) - eps I in PSD  <=>  A = -svec(M_j basis), b = -eps svec(I).
    a_low = np.zeros((n_metrics * s_dim, n_x))
    basis_svec = svec(basis).T  # (S, P)
    for j in range(n_metrics):
        a_low[j * s_dim:(j + 1) * s_dim, j * n_basis:(j + 1) * n_basis] = -basis_svec
    b_low = np.tile(-min_eigenvalue * eye, n_metrics)
    a_trace = np.zeros((1, n_x))
    a_trace[0, :n_params] = np.tile(np.trace(basis, axis1=1, axis2=2), n_metrics)
    blocks, rhs = [a_trace, a_cond, a_low], [[float(n_metrics * d)], np.zeros(n * s_dim), b_low]
    cones = [clarabel.ZeroConeT(1)] + [clarabel.PSDTriangleConeT(d)] * (n + n_metrics)
    q = np.zeros(n_x)
    if spread is None:
        q[-1] = -1.0
    else:  # floor <= t_i <= cap as 2n nonnegative slacks
        bounds = np.zeros((2 * n, n_x))
        bounds[np.arange(n), n_params + np.arange(n)] = -1.0  # t_i - floor >= 0
        bounds[n + np.arange(n), n_params + np.arange(n)] = 1.0  # cap - t_i >= 0
        blocks.append(bounds)
        rhs.append(np.concatenate([np.full(n, -spread[0]), np.full(n, spread[1])]))
        cones.append(clarabel.NonnegativeConeT(2 * n))
        q[n_params:] = -1.0 / n
    a_mat = sparse.csc_matrix(np.vstack(blocks))
    b = np.concatenate(rhs)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 100
    started = time.perf_counter()
    solver = clarabel.DefaultSolver(sparse.csc_matrix((n_x, n_x)), q, a_mat, b, cones, settings)
    solution = solver.solve()
    seconds = time.perf_counter() - started
    status = str(solution.status)
    if "Solved" not in status:
        return MetricSolution(None, -np.inf, status, seconds)
    x = np.asarray(solution.x)
    metrics = metrics_from_vector(x[:n_params], n_metrics, d)
    metrics = 0.5 * (metrics + np.swapaxes(metrics, 1, 2))
    return MetricSolution(metrics, float(x[n_params:].min()), status, seconds)


def fit_metric(states: np.ndarray, pool: np.ndarray, mixture, a: np.ndarray, metric_mixture, gamma: float, *,
               margin: float, rounds: int = 3, exchange: int = 48, min_eigenvalue: float = 1e-2,
               spread_cap: float | None = None) -> dict:  # fmt: skip
    """The metric SDP with a worst-case exchange against a denser pool of states.

    Args:
        states: shape (n, d), the initial sample (demonstration and region states).
        pool: shape (m, d), further states (disjoint from the final check grid); after each
            solve, the ``exchange`` pool states with the largest violation of
            ``Q <= -margin I`` join the sample.
        mixture, a, metric_mixture, gamma: the fixed field and metric weights.
        margin: the condition the result must meet on the sample and pool (``<= -margin I``).
        rounds: solves at most.
        spread_cap: None: maximise the worst slack; a number: maximise the mean per-state slack,
            each between ``margin`` and ``spread_cap`` (see :func:`solve_metric_sdp`).

    Returns:
        ``{"metrics"`` (Km, d, d) or None, ``"slack"`` at the sample, ``"pool_max_eig"``,
        ``"feasible"`` (slack >= margin and pool_max_eig <= -margin / 2), ``"solves"``, ``"seconds"``,
        ``"sample"``: the states of the last solve (the initial ones plus those exchanged in)``}``.
    """
    d, km = states.shape[1], metric_mixture.n_components
    sample = states
    operator = condition_operator(sample, mixture, a, metric_mixture, gamma)
    record = {"metrics": None, "slack": -np.inf, "pool_max_eig": np.inf, "feasible": False, "solves": 0, "seconds": 0.0,
              "sample": sample}
    for _ in range(rounds):
        spread = None if spread_cap is None else (margin, spread_cap)
        solution = solve_metric_sdp(operator, km, d, min_eigenvalue, spread)
        record["solves"] += 1
        record["seconds"] += solution.seconds
        record["slack"] = solution.slack
        record["status"] = solution.status
        record["sample"] = sample
        if solution.metrics is None or solution.slack < margin:
            record["metrics"] = solution.metrics
            return record  # infeasible on the sample already: more states cannot help
        eig = pointwise_max_eigenvalues(pool, mixture, a, metric_mixture, solution.metrics, gamma)
        record.update(metrics=solution.metrics, pool_max_eig=float(eig.max()))
        if eig.max() <= -0.5 * margin:
            record["feasible"] = True
            return record
        worst = pool[np.argsort(eig)[::-1][:exchange]]
        sample = np.vstack([sample, worst])
        operator = np.concatenate([operator, condition_operator(worst, mixture, a, metric_mixture, gamma)])
    return record


def field_condition_operator(z: np.ndarray, mixture, metric_mixture, metrics: np.ndarray, gamma: float):
    """The condition matrices as an affine map of the field's A_k, for fixed M_j.

    With the metric fixed, ``Q(z) = J^T M + M J + Mdot + gamma M`` is affine in the A_k too:
    J and ``f = J z`` are linear in them, and Mdot is linear in f.

    Returns:
        (constant, linear): shapes (n, d, d) and (n, K d d, d, d), with
        ``Q(z_i) = constant[i] + sum_c a_c linear[i, c]`` for ``a = A.ravel()`` (A of shape (K, d, d)).
    """
    n, d = z.shape
    h = mixture.responsibilities(z)
    w, grad_w = responsibilities_and_gradients(metric_mixture, z)
    metric = np.einsum("nj,jab->nab", w, metrics)
    grad_metric = np.einsum("njr,jab->nrab", grad_w, metrics)  # d M / d f_r, shape (n, d, d, d)
    unit = np.zeros((d, d, d, d))  # unit[r, c] = E_rc
    for r in range(d):
        for c in range(d):
            unit[r, c, r, c] = 1.0
    me = np.einsum("nab,rcbe->nrcae", metric, unit)  # M E_rc
    sym = me + np.swapaxes(me, 3, 4)  # E_rc^T M + M E_rc
    rate = np.einsum("nc,nrab->nrcab", z, grad_metric)  # z_c dM/df_r
    per_k = h[:, :, None, None, None, None] * (sym + rate)[:, None]  # (n, K, r, c, d, d)
    return gamma * metric, per_k.reshape(n, -1, d, d)


def fit_field(z_fit: np.ndarray, v_fit: np.ndarray, states: np.ndarray, mixture, metric_mixture, metrics: np.ndarray,
              gamma: float, a_anchor: np.ndarray, *, margin: float, ridge: float) -> tuple[np.ndarray | None, str, float]:  # fmt: skip
    """Least-squares A_k under the pointwise condition at ``states``, for fixed M_j (a convex QP with LMIs).

    Minimises ``mean_i |f(z_i) - v_i|^2 + ridge |A - a_anchor|^2`` over the fit data subject to
    ``Q(s) <= -margin I`` at every state s of ``states``.

    Returns:
        (A of shape (K, d, d) or None on failure, Clarabel status, seconds).
    """
    import clarabel
    from scipy import sparse

    k, d = mixture.n_components, z_fit.shape[1]
    n_var = k * d * d
    h = mixture.responsibilities(z_fit)
    # f_i[r] = sum_{k,c} h_ik z_ic A_k[r, c]: design rows (i, r), columns (k, r, c).
    design = np.zeros((len(z_fit), d, k, d, d))
    for r in range(d):
        design[:, r, :, r, :] = h[:, :, None] * z_fit[:, None, :]
    design = design.reshape(len(z_fit) * d, n_var)
    n = len(z_fit)
    hessian = 2.0 * (design.T @ design / n + ridge * np.eye(n_var))
    linear = -2.0 * (design.T @ v_fit.ravel() / n + ridge * a_anchor.ravel())
    constant, operator = field_condition_operator(states, mixture, metric_mixture, metrics, gamma)
    s_dim = d * (d + 1) // 2
    # -(constant + L a) - margin I in PSD  <=>  A x = svec(L a), b = svec(-constant - margin I).
    a_mat = np.swapaxes(svec(operator), 1, 2).reshape(len(states) * s_dim, n_var)
    b = svec(-constant - margin * np.eye(d)[None]).ravel()
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 100
    started = time.perf_counter()
    solver = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(hessian)), linear, sparse.csc_matrix(a_mat), b,
                                    [clarabel.PSDTriangleConeT(d)] * len(states), settings)  # fmt: skip
    solution = solver.solve()
    seconds = time.perf_counter() - started
    status = str(solution.status)
    if "Solved" not in status:
        return None, status, seconds
    return np.asarray(solution.x).reshape(k, d, d), status, seconds


def least_squares_terms(z_fit: np.ndarray, v_fit: np.ndarray, mixture) -> tuple[np.ndarray, np.ndarray]:
    """``(G, c)`` of ``mean_i |f(z_i) - v_i|^2 = a^T G a - 2 c^T a + const`` for ``a = A.ravel()``."""
    k, d = mixture.n_components, z_fit.shape[1]
    h = mixture.responsibilities(z_fit)
    # f_i[r] = sum_{k,c} h_ik z_ic A_k[r, c]: design rows (i, r), columns (k, r, c).
    design = np.zeros((len(z_fit), d, k, d, d))
    for r in range(d):
        design[:, r, :, r, :] = h[:, :, None] * z_fit[:, None, :]
    design = design.reshape(len(z_fit) * d, k * d * d)
    return design.T @ design / len(z_fit), design.T @ v_fit.ravel() / len(z_fit)


def joint_step(least_squares: tuple[np.ndarray, np.ndarray], states: np.ndarray, mixture, metric_mixture,
               a0: np.ndarray, metrics0: np.ndarray, gamma: float, *, margin: float, step_weight: float,
               min_eigenvalue: float, ridge: float = 0.0) -> tuple[np.ndarray | None, np.ndarray | None, str, float]:  # fmt: skip
    """One convex step in A_k and M_j together: the condition linearised at (a0, metrics0).

    ``Q(A, M)`` is bilinear; its linearisation ``Q(A0, M0) + dQ/dA (A - A0) + dQ/dM (M - M0)`` is
    affine, so ``min LS(A) + step_weight (|A - A0|^2 + |M - M0|^2)`` subject to the linearised
    ``Q <= -margin I`` at ``states``, ``M_j >= min_eigenvalue I`` and ``sum_j tr M_j = Km d`` is
    a convex QP with LMIs. The neglected term (bilinear in the steps) is why the caller must
    evaluate the exact condition afterwards and shrink the step (raise ``step_weight``) when it fails.

    Args:
        least_squares: :func:`least_squares_terms` of the fit data.

    Returns:
        (A (K, d, d), M_j (Km, d, d), Clarabel status, seconds); None, None on failure.
    """
    import clarabel
    from scipy import sparse

    k, d = mixture.n_components, states.shape[1]
    km = metric_mixture.n_components
    basis = _symmetric_basis(d)
    n_a, n_m = k * d * d, km * len(basis)
    m0 = np.concatenate([mj[np.triu_indices(d)] for mj in metrics0])
    gram, cross = least_squares
    hessian = np.zeros((n_a + n_m, n_a + n_m))
    hessian[:n_a, :n_a] = 2.0 * (gram + (ridge + step_weight) * np.eye(n_a))
    hessian[n_a:, n_a:] = 2.0 * step_weight * np.eye(n_m)
    linear = np.concatenate([-2.0 * (cross + (ridge + step_weight) * a0.ravel()), -2.0 * step_weight * m0])
    constant_a, op_a = field_condition_operator(states, mixture, metric_mixture, metrics0, gamma)  # Q(A, M0)
    op_m = condition_operator(states, mixture, a0, metric_mixture, gamma)  # Q(A0, M)
    q0 = np.einsum("c,ncij->nij", m0, op_m)  # Q(A0, M0)
    # Q_lin = Q(A, M0) + Q(A0, M) - Q(A0, M0) = constant_a + op_a a + op_m m - q0.
    s_dim = d * (d + 1) // 2
    n_s = len(states)
    a_cond = np.concatenate([np.swapaxes(svec(op_a), 1, 2), np.swapaxes(svec(op_m), 1, 2)], axis=2)
    a_cond = a_cond.reshape(n_s * s_dim, n_a + n_m)
    b_cond = svec(q0 - constant_a - margin * np.eye(d)[None]).ravel()
    eye = svec(np.eye(d))
    a_low = np.zeros((km * s_dim, n_a + n_m))
    basis_svec = svec(basis).T
    for j in range(km):
        a_low[j * s_dim:(j + 1) * s_dim, n_a + j * len(basis):n_a + (j + 1) * len(basis)] = -basis_svec
    a_trace = np.zeros((1, n_a + n_m))
    a_trace[0, n_a:] = np.tile(np.trace(basis, axis1=1, axis2=2), km)
    a_mat = sparse.csc_matrix(np.vstack([a_trace, a_cond, a_low]))
    b = np.concatenate([[float(km * d)], b_cond, np.tile(-min_eigenvalue * eye, km)])
    cones = [clarabel.ZeroConeT(1)] + [clarabel.PSDTriangleConeT(d)] * (n_s + km)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 100
    started = time.perf_counter()
    solver = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(hessian)), linear, a_mat, b, cones, settings)
    solution = solver.solve()
    seconds = time.perf_counter() - started
    status = str(solution.status)
    if "Solved" not in status:
        return None, None, status, seconds
    x = np.asarray(solution.x)
    metrics = metrics_from_vector(x[n_a:], km, d)
    return x[:n_a].reshape(k, d, d), 0.5 * (metrics + np.swapaxes(metrics, 1, 2)), status, seconds


class ConditionEvaluator:
    """The pointwise condition at fixed states, with the mixture terms computed once.

    h_k, w_j and grad w_j depend on the states only, not on A_k or M_j, so repeated evaluations
    for new (A, M) pairs (the sequential scheme's line search) cost a few einsums.

    Args:
        states: shape (n, d).
        mixture, metric_mixture: the field's and the metric's mixtures.
    """

    def __init__(self, states: np.ndarray, mixture, metric_mixture) -> None:
        self.states = states
        self.h = mixture.responsibilities(states)
        self.w, self.grad_w = responsibilities_and_gradients(metric_mixture, states)

    def max_eigenvalues(self, a: np.ndarray, metrics: np.ndarray, gamma: float) -> np.ndarray:
        """Largest eigenvalue of ``J^T M + M J + Mdot + gamma M`` at each state, shape (n,)."""
        jac = np.einsum("nk,kij->nij", self.h, a)
        f = np.einsum("nij,nj->ni", jac, self.states)
        metric = np.einsum("nk,kij->nij", self.w, metrics)
        rate = np.einsum("nk,kij->nij", np.einsum("nkd,nd->nk", self.grad_w, f), metrics)
        mj = metric @ jac
        q = np.swapaxes(mj, 1, 2) + mj + rate + gamma * metric
        q = 0.5 * (q + np.swapaxes(q, 1, 2))
        if q.shape[1] == 2:  # closed form: (a + c)/2 + sqrt(((a - c)/2)^2 + b^2)
            half = 0.5 * (q[:, 0, 0] + q[:, 1, 1])
            return half + np.sqrt((0.5 * (q[:, 0, 0] - q[:, 1, 1])) ** 2 + q[:, 0, 1] ** 2)
        return np.linalg.eigvalsh(q)[:, -1]
