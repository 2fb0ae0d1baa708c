"""Contraction conditions of a constant metric, checked numerically.

For ``f(x) = sum_k h_k(x) A_k (x - x*)`` the virtual system ``ydot = sum_k h_k(x) A_k (y - x*)``
has Jacobian ``J(x) = sum_k h_k(x) A_k`` in y. Because h_k >= 0 and sum_k h_k = 1,

.. math::

    A_k^T M + M A_k + \\gamma M \\preceq 0 \\quad \\forall k
    \\;\\Rightarrow\\; J^T M + M J \\preceq -\\gamma M \\text{ everywhere,}

so ``|x(t) - x*|_M <= exp(-gamma t / 2) |x(0) - x*|_M`` from every start (partial
contraction). The symbolic form of these inequalities lives in :mod:`cdsp.learn.problem`;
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
