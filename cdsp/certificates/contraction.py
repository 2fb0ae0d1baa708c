"""Contraction conditions of a constant metric, checked numerically.

For ``f(x) = sum_k h_k(x) A_k (x - x*)`` the virtual system ``ydot = sum_k h_k(x) A_k (y - x*)``
has Jacobian ``J(x) = sum_k h_k(x) A_k`` in y. Because h_k >= 0 and sum_k h_k = 1,

.. math::

    A_k^T M + M A_k + \\gamma M \\preceq 0 \\quad \\forall k
    \\;\\Rightarrow\\; J^T M + M J \\preceq -\\gamma M \\text{ everywhere,}

so ``|x(t) - x*|_M <= exp(-gamma t / 2) |x(0) - x*|_M`` from every start (partial
contraction). The symbolic form of these inequalities lives in :mod:`cdsp.learn.constant_metric.problem`;
this module is the independent numerical check run after every fit.
"""

from __future__ import annotations

import numpy as np


def lmi_matrices(a: np.ndarray, metric: np.ndarray, gamma: float) -> np.ndarray:
    """The K symmetric matrices ``A_k^T M + M A_k + gamma M``.

    Args:
        a: shape (K, d, d), the regression matrices.
        metric: shape (d, d), symmetric positive definite.
        gamma: contraction rate (in the time unit of ``a``).

    Returns:
        shape (K, d, d).
    """
    ma = metric[None, :, :] @ a
    q = np.swapaxes(ma, 1, 2) + ma + gamma * metric[None, :, :]
    return 0.5 * (q + np.swapaxes(q, 1, 2))


def lmi_max_eigenvalue(a: np.ndarray, metric: np.ndarray, gamma: float) -> float:
    """Largest eigenvalue over k of ``A_k^T M + M A_k + gamma M``: negative means contracting."""
    return float(np.linalg.eigvalsh(lmi_matrices(a, metric, gamma)).max())


def metric_condition_number(metric: np.ndarray) -> float:
    """cond(M): the factor by which a Euclidean distance may grow on the way to the goal."""
    eig = np.linalg.eigvalsh(metric)
    return float(eig.max() / eig.min())


def is_positive_definite(metric: np.ndarray, *, tol: float = 0.0) -> bool:
    """Whether a symmetric matrix has all eigenvalues above ``tol``."""
    sym = 0.5 * (metric + metric.T)
    return bool(np.all(np.isfinite(sym)) and np.linalg.eigvalsh(sym).min() > tol)


# --- state-dependent metric M(x) = sum_j w_j(x) M_j (docs/design.md#the-state-dependent-metric) ---
#
# The weights w_j are the responsibilities of a "metric mixture": the field's priors and
# means with covariances Sigma_j + s^2 I (see cdsp.learn.state_dependent.training), so their gradients,
# and hence Mdot, stay bounded where the field's responsibilities switch sharply. As a convex
# combination of SPD matrices, M(x) >= min_j lambda_min(M_j) I everywhere: uniformly positive
# definite by construction. The virtual system ydot = J(x) (y - x*), J(x) = sum_k h_k(x) A_k,
# contracts in M(x(t)) where J^T M + M J + Mdot <= -gamma M, with Mdot = sum_j (grad w_j . f) M_j:
# the gradients of the weights enter through Mdot (x(t) is the virtual system's input).
# Then V = (x - x*)^T M(x) (x - x*) obeys dV/dt = e^T (J^T M + M J + Mdot) e <= -gamma V.


def responsibilities_and_gradients(mixture, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h_k(z) and their gradients, for many states.

    With ``log w_k = log pi_k - log|Sigma_k|/2 - (z - mu_k)^T Sigma_k^{-1} (z - mu_k) / 2`` and
    ``g_k = -Sigma_k^{-1} (z - mu_k)``: ``grad h_k = h_k (g_k - sum_j h_j g_j)``.

    Args:
        mixture: a :class:`cdsp.data.gaussian_mixture.GaussianMixture`.
        z: shape (n, d).

    Returns:
        h: shape (n, K); grad_h: shape (n, K, d).
    """
    h = mixture.responsibilities(z)
    precision = np.linalg.inv(mixture.covariances)
    g = -np.einsum("kij,nkj->nki", precision, z[:, None, :] - mixture.means[None, :, :])
    mean_g = np.einsum("nk,nki->ni", h, g)
    return h, h[:, :, None] * (g - mean_g[:, None, :])


def pointwise_condition_matrices(z, mixture, a, metric_mixture, metrics, gamma: float) -> np.ndarray:
    """``J^T M + M J + Mdot + gamma M`` at each state (scaled, goal-centred coordinates).

    Args:
        z: shape (n, d), states ``(x - x*) / L``.
        mixture: the field's mixture (K components), weights h_k of ``J = sum_k h_k A_k``.
        a: shape (K, d, d), the field's matrices.
        metric_mixture: the metric's mixture (Km components), weights w_j.
        metrics: shape (Km, d, d), the SPD matrices M_j of ``M(z) = sum_j w_j(z) M_j``.
        gamma: contraction rate in scaled time.

    Returns:
        shape (n, d, d), symmetric; all negative definite means the condition holds at every state.
    """
    h = mixture.responsibilities(z)
    w, grad_w = responsibilities_and_gradients(metric_mixture, z)
    jac = np.einsum("nk,kij->nij", h, a)
    f = np.einsum("nij,nj->ni", jac, z)
    metric = np.einsum("nk,kij->nij", w, metrics)
    metric_rate = np.einsum("nk,kij->nij", np.einsum("nkd,nd->nk", grad_w, f), metrics)
    mj = metric @ jac
    q = np.swapaxes(mj, 1, 2) + mj + metric_rate + gamma * metric
    return 0.5 * (q + np.swapaxes(q, 1, 2))


def pointwise_max_eigenvalues(z, mixture, a, metric_mixture, metrics, gamma: float) -> np.ndarray:
    """Largest eigenvalue of :func:`pointwise_condition_matrices` at each state, shape (n,)."""
    out = np.empty(len(z))
    for start in range(0, len(z), 20_000):  # bounded memory on dense 3-D grids
        part = slice(start, start + 20_000)
        q = pointwise_condition_matrices(z[part], mixture, a, metric_mixture, metrics, gamma)
        out[part] = np.linalg.eigvalsh(q)[:, -1]
    return out


def state_dependent_metric(z: np.ndarray, metric_mixture, metrics: np.ndarray) -> np.ndarray:
    """``M(z) = sum_j w_j(z) M_j``, shape (n, d, d)."""
    return np.einsum("nk,kij->nij", metric_mixture.responsibilities(z), metrics)


def generalised_squared_distance(z: np.ndarray, metric_mixture, metrics: np.ndarray) -> np.ndarray:
    """``V(z) = z^T M(z) z`` for states (n, d) relative to the goal, shape (n,)."""
    return np.einsum("ni,nij,nj->n", z, state_dependent_metric(z, metric_mixture, metrics), z)


def face_exit_points(faces: np.ndarray, box, mixture, a: np.ndarray) -> np.ndarray:
    """Which face points of ``box`` the field ``f = sum_k h_k A_k z`` does not enter the box from.

    A point on the face ``x_i = upper_i`` is an exit point when ``f_i >= 0``, on ``x_i = lower_i``
    when ``f_i <= 0`` (on an edge or corner, when that holds for any face it lies on).

    Args:
        faces: shape (n, d), points on the box's faces (:meth:`cdsp.certificates.region.Box.boundary`).
        box: the :class:`cdsp.certificates.region.Box`.
        mixture, a: the field (scaled, goal-centred coordinates).

    Returns:
        shape (n,), bool.
    """
    f = np.einsum("nk,kij,nj->ni", mixture.responsibilities(faces), a, faces)
    tol = 1e-12 * np.maximum(1.0, np.abs(box.size))
    on_upper = np.abs(faces - box.upper) <= tol
    on_lower = np.abs(faces - box.lower) <= tol
    return np.any((on_upper & (f >= 0)) | (on_lower & (f <= 0)), axis=1)


def verify_pointwise_condition(mixture, a, metric_mixture, metrics, gamma: float, box, per_axis: int, *,
                               level_safety: float = 0.98) -> dict:  # fmt: skip
    """The dense check of a state-dependent model on a box (scaled, goal-centred coordinates).

    The check states are the ``per_axis``^d cell centres of a regular grid over ``box`` (a
    :class:`cdsp.certificates.region.Box`), independent of any training sample.

    Args:
        mixture, a, metric_mixture, metrics, gamma: as for :func:`pointwise_condition_matrices`.
        box: the region, containing the goal (the origin) in its interior.
        per_axis: grid cells per axis.
        level_safety: the reported sublevel is this fraction of the minimum of V over the
            face points where the field does not point strictly into the box (the faces are
            sampled, not searched); with no such point, every state of the box (level above
            the largest V sampled on the box).

    Returns:
        ``{"margin"``: largest eigenvalue of the condition over the grid (negative: verified),
        ``"worst_state"``: where it occurs (d,), ``"n_checked"``, ``"per_axis"``,
        ``"lipschitz_margin"``: margin + (finite-difference Lipschitz constant per axis) x
        (half a cell per axis), an estimate of the worst value between grid points,
        ``"level"``: the certified sublevel of ``V(z) = z^T M(z) z`` inside the box,
        ``"exit_fraction"``: share of the sampled face points where the field does not point
        strictly into the box,
        ``"box"``: the box as a dict ``}``.
    """
    grid = box.grid(per_axis)
    eig = pointwise_max_eigenvalues(grid, mixture, a, metric_mixture, metrics, gamma)
    cube = eig.reshape((per_axis,) * box.dim)
    cell = box.size / per_axis
    slope_bound = 0.0
    for axis in range(box.dim):
        if per_axis > 1:
            slope = np.abs(np.diff(cube, axis=axis)).max() / cell[axis]
            slope_bound += slope * cell[axis] / 2
    faces = box.boundary(max(8, int(round(per_axis * (2.5 if box.dim == 2 else 1.5)))))
    v_faces = generalised_squared_distance(faces, metric_mixture, metrics)
    exits = face_exit_points(faces, box, mixture, a)
    # {x in box : V <= c} is forward invariant when V falls inside the box (the condition) and the
    # field points into the box wherever the sublevel touches a face: c below V at every face
    # point where the field does not point strictly inwards (all of V on the box if there is none).
    if np.any(exits):
        level = level_safety * float(v_faces[exits].min())
    else:
        level = float(max(v_faces.max(), generalised_squared_distance(grid, metric_mixture, metrics).max())) * 1.01
    worst = int(np.argmax(eig))
    return {
        "margin": float(eig[worst]),
        "worst_state": grid[worst].tolist(),
        "n_checked": int(len(grid)),
        "per_axis": int(per_axis),
        "lipschitz_margin": float(eig[worst] + slope_bound),
        "level": level,
        "exit_fraction": float(np.mean(exits)),
        "box": box.to_dict(),
    }
