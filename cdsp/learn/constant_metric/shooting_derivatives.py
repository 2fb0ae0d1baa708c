"""Exact first and second derivatives of the trajectory problem's shooting equalities, by their structure.

Each shooting equality ``E(s_i; A) - Z_i = 0`` runs ``substeps`` Euler steps of the mixture field
``F(z; A) = sum_k h_k(z) A_k z`` from the interval's start ``s_i`` (the path's start, or the
previous node). Every interval depends on all the ``K d^2`` entries ``theta`` of the ``A_k``, so
CasADi's own derivatives (colouring the Jacobian and the Hessian of the Lagrangian) need about one
sweep through all the nodes per entry of ``theta``: on a K = 10 latent fit they were 66 and 22 ms of
an iteration's 111 ms. Written out by hand, both are a few vectorised sweeps:

- forward, the sensitivities ``S_j = d z_j / d(theta, s)`` of each Euler step's state (the field is
  linear in ``theta``, so ``dF/dtheta`` is ``h_k(z) z`` placed in the rows of ``A_k``);
- backward, the adjoints ``mu_j`` of the multipliers ``lambda_i`` through the steps;
- the Hessian of ``lambda_i^T E(s_i; A)`` is then the sum over the steps of each step's local
  Hessian of ``h mu_{j+1}^T F(z_j; A)`` in ``(z, theta)`` (zero in ``theta theta``: F is linear
  in it), pulled back by ``[S_j; (I, 0)]``. Its ``theta theta`` block, summed over all intervals,
  is one matrix product per step.

The softmax responsibilities of fixed Gaussians have closed-form derivatives: with ``g_k = -P_k
(z - m_k)`` the gradient of component k's log weight, ``e_k = g_k - sum_j h_j g_j``,
``dh_k = h_k e_k`` and ``d2h_k = h_k (e_k e_k^T - P_k + sum_j h_j P_j - sum_j h_j e_j e_j^T)``.

The problem is the same NLP (the functions here replace CasADi's automatic ones through
``nlpsol``'s ``jac_g`` and ``hess_lag`` options); tests compare both with CasADi's own at random
points.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from cdsp.learn.constant_metric.problem import responsibilities


def _selection(k: int, d: int, r: int) -> ca.DM:
    """(K d^2, K d) constant: row ``(c, r, col)`` of theta takes row ``(c, col)`` of a (K d, n) matrix."""
    rows = [c * d * d + r * d + col for c in range(k) for col in range(d)]
    return ca.DM(ca.Sparsity.triplet(k * d * d, k * d, rows, list(range(k * d))), 1.0)


class _Step:
    """The field's terms at one Euler step's states ``z`` (d, n) for fixed Gaussians and symbolic A_k."""

    def __init__(self, z, a_list, means, precisions, log_weights):
        d, n = z.shape
        self.z = z
        grads, logs = [], []
        for c, precision in enumerate(precisions):
            offset = z - ca.repmat(means[c, :].T, 1, n)
            g_c = -(precision @ offset)
            grads.append(g_c)
            logs.append(log_weights[c] + 0.5 * ca.sum1(offset * g_c))
        self.h = responsibilities(logs)
        mean_grad = sum(ca.repmat(h_c, d, 1) * g_c for h_c, g_c in zip(self.h, grads, strict=True))
        self.e = [g_c - mean_grad for g_c in grads]
        self.dh = [ca.repmat(h_c, d, 1) * e_c for h_c, e_c in zip(self.h, self.e, strict=True)]
        self.y = [a_c @ z for a_c in a_list]
        self.a_list, self.precisions = a_list, precisions
        self.velocity = sum(ca.repmat(h_c, d, 1) * y_c for h_c, y_c in zip(self.h, self.y, strict=True))
        # F_z[r][q] = sum_k h_k A_k[r, q] + (A_k z)_r dh_k[q], each (1, n)
        self.jac = [[sum(h_c * a_c[r, q] + y_c[r, :] * dh_c[q, :] for h_c, a_c, y_c, dh_c
                         in zip(self.h, a_list, self.y, self.dh, strict=True)) for q in range(d)]
                    for r in range(d)]  # fmt: skip
        # (K d, n): rows (k, col) of h_k z_col, the field's derivative in the entries of A_k's rows
        self.features = ca.vertcat(*[ca.repmat(h_c, d, 1) * z for h_c in self.h])

    def curvature(self, mu, step):
        """The local Hessian of ``step * mu^T F(z; A)``: its ``zz`` part [r][q] (1, n) and its ``z theta`` part.

        Returns:
            (zz, ztheta_rows): ``ztheta_rows[q]`` is (K d, n), rows ``(k, col)`` of
            ``d/dz_q (h_k z_col)``; the ``z_q theta`` entry of row ``(k, r, col)`` is it times
            ``step * mu_r`` (placed by :func:`_selection`).
        """
        d = self.z.shape[0]
        a = [ca.sum1(mu * y_c) for y_c in self.y]  # mu^T A_k z, (1, n)
        b = [a_c.T @ mu for a_c in self.a_list]  # A_k^T mu, (d, n)
        ah = [a_c * h_c for a_c, h_c in zip(a, self.h, strict=True)]
        ah_total = sum(ah)
        zz = []
        for r in range(d):
            row = []
            for q in range(d):
                mean_precision = sum(h_c * p_c[r, q] for h_c, p_c in zip(self.h, self.precisions, strict=True))
                covariance = sum(h_c * e_c[r, :] * e_c[q, :] for h_c, e_c in zip(self.h, self.e, strict=True))
                own = sum(ah_c * (e_c[r, :] * e_c[q, :] - p_c[r, q]) + dh_c[r, :] * b_c[q, :] + b_c[r, :] * dh_c[q, :]
                          for ah_c, e_c, p_c, dh_c, b_c in zip(ah, self.e, self.precisions, self.dh, b, strict=True))
                row.append(step * (own + ah_total * (mean_precision - covariance)))
            zz.append(row)
        ztheta = []
        for q in range(d):
            blocks = []
            for h_c, dh_c in zip(self.h, self.dh, strict=True):
                block = ca.repmat(dh_c[q, :], d, 1) * self.z
                blocks.append(block + ca.vertcat(*[h_c if col == q else ca.MX.zeros(1, h_c.shape[1]) for col in range(d)]))
            ztheta.append(ca.vertcat(*blocks))
        return zz, ztheta


def euler_derivatives(start, step, a_list, means, precisions, log_weights, substeps: int, lam=None):
    """Sensitivities (and with ``lam``, the Lagrangian's Hessian blocks) of ``substeps`` Euler steps from ``start``.

    Args:
        start: (d, n) each interval's start state ``s``.
        step: (1, n) each interval's Euler step length.
        a_list: the K symbolic (d, d) ``A_k``; means (K, d), precisions (K of (d, d)), log_weights
            (K,): the fixed Gaussians.
        lam: (d, n) multipliers of the intervals' equalities, or None for the first derivatives only.

    Returns:
        dict with ``theta`` (d of (K d^2, n): row r's derivative in theta, per interval), ``start``
        ([r][q] (1, n): d z_r / d s_q); with ``lam`` also ``hess_theta`` (K d^2, K d^2, summed over
        the intervals), ``hess_theta_start`` (d of (K d^2, n): the theta-s_q block per interval) and
        ``hess_start`` ([q][p] (1, n)).
    """
    d, n = start.shape
    k = len(a_list)
    nth = k * d * d
    select = [_selection(k, d, r) for r in range(d)]
    steps = ca.repmat(step, nth, 1)
    z = start
    s_theta = [ca.MX.zeros(nth, n) for _ in range(d)]
    s_start = [[ca.MX.ones(1, n) if r == q else ca.MX.zeros(1, n) for q in range(d)] for r in range(d)]
    trail = []
    for j in range(substeps):
        term = _Step(z, a_list, means, precisions, log_weights)
        trail.append((term, s_theta, s_start, j == 0))
        field_theta = [select[r] @ term.features for r in range(d)]
        if j == 0:  # z_0 = s does not depend on theta
            s_theta = [steps * field_theta[r] for r in range(d)]
        else:
            s_theta = [s_theta[r] + steps * (sum(ca.repmat(term.jac[r][q], nth, 1) * s_theta[q] for q in range(d))
                                             + field_theta[r]) for r in range(d)]  # fmt: skip
        s_start = [[s_start[r][q] + step * sum(term.jac[r][p] * s_start[p][q] for p in range(d)) for q in range(d)]
                   for r in range(d)]  # fmt: skip
        z = z + ca.repmat(step, d, 1) * term.velocity
    out = {"theta": s_theta, "start": s_start}
    if lam is None:
        return out
    mu = lam
    hess_theta = ca.MX.zeros(nth, nth)
    hess_theta_start = [ca.MX.zeros(nth, n) for _ in range(d)]
    hess_start = [[ca.MX.zeros(1, n) for _ in range(d)] for _ in range(d)]
    for term, s_theta, s_start, first in reversed(trail):
        zz, ztheta = term.curvature(mu, step)
        mixed = [sum(select[r] @ ztheta[q] * ca.repmat(step * mu[r, :], nth, 1) for r in range(d)) for q in range(d)]
        if first:  # z_0 = s: no theta sensitivity yet
            lifted = mixed
        else:
            spread = [sum(ca.repmat(zz[q][p], nth, 1) * s_theta[p] for p in range(d)) for q in range(d)]
            lifted = [spread[q] + mixed[q] for q in range(d)]
            half = [0.5 * spread[q] + mixed[q] for q in range(d)]
            product = ca.horzcat(*s_theta) @ ca.horzcat(*half).T
            hess_theta = hess_theta + product + product.T
        for q in range(d):
            hess_theta_start[q] = hess_theta_start[q] + sum(lifted[r] * ca.repmat(s_start[r][q], nth, 1) for r in range(d))
            for p in range(d):
                hess_start[q][p] = hess_start[q][p] + sum(s_start[r][q] * zz[r][t] * s_start[t][p]
                                                          for r in range(d) for t in range(d))  # fmt: skip
        # mu_j = mu_{j+1} + step F_z(z_j)^T mu_{j+1}
        mu = ca.vertcat(*[mu[q, :] + step * sum(term.jac[r][q] * mu[r, :] for r in range(d)) for q in range(d)])
    out.update(hess_theta=hess_theta, hess_theta_start=hess_theta_start, hess_start=hess_start)
    return out


def sparse_from_triplets(n_rows: int, n_cols: int, rows: np.ndarray, cols: np.ndarray, values) -> ca.MX:
    """A sparse MX matrix with ``values[j]`` (an MX column) at ``(rows[j], cols[j])``, duplicates summed."""
    keys = np.asarray(cols, dtype=np.int64) * n_rows + np.asarray(rows, dtype=np.int64)
    unique, inverse = np.unique(keys, return_inverse=True)
    pattern = ca.Sparsity.triplet(n_rows, n_cols, (unique % n_rows).tolist(), (unique // n_rows).tolist())
    if len(unique) == len(keys):
        nonzeros = values[np.argsort(inverse).tolist()]
    else:
        gather = ca.DM(ca.Sparsity.triplet(len(unique), len(keys), inverse.tolist(), list(range(len(keys)))), 1.0)
        nonzeros = gather @ values
    return ca.MX(pattern, nonzeros)
