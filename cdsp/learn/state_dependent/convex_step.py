"""One convex step of cdsp-sd in A_k and M_j together: the pointwise condition, linearised, as conic constraints (Clarabel).

For a field ``f(z) = sum_k h_k(z) A_k z`` (virtual-system Jacobian ``J = sum_k h_k A_k``)
and a metric ``M(z) = sum_j w_j(z) M_j`` with fixed weights w_j, the condition of
docs/design.md#the-state-dependent-metric at a state z,

    Q(z) = J^T M + M J + Mdot + gamma M,   Mdot = sum_j (grad w_j . f) M_j,

is linear in the M_j for fixed A_k (:func:`condition_operator`) and affine in the A_k for fixed
M_j (:func:`field_condition_operator`). :func:`joint_step` moves both together under the
condition linearised around the current pair (a d x d cone per sample state), minimising a
least-squares velocity objective (:func:`least_squares_terms`) plus a step penalty. The problem
is assembled directly as Clarabel's ``A x + s = b`` data: a modelling layer (cvxpy) would spend
longer canonicalising a few hundred small cones than Clarabel spends solving them.

Normalisation: the condition is homogeneous in the M_j, so ``sum_j trace(M_j) = Km d``.

A finite sample of states certifies nothing between them: the caller checks the exact condition
on a denser pool (:class:`ConditionEvaluator`) and, for the certificate, on the independent
dense grid of :func:`cdsp.certificates.contraction.verify_pointwise_condition`.
"""

from __future__ import annotations

import time

import numpy as np

from cdsp.certificates.contraction import responsibilities_and_gradients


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
