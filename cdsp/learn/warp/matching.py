"""Greedy diffeomorphic matching: a :class:`~cdsp.data.warp.GaussianWarp` that moves source points onto targets.

After Perrin and Schlehuber-Caissier (2016): each step takes one of the worst-matched points,
moves it a fraction ``beta`` of the way to its target and chooses, among radii above the
invertibility bound, the one whose Gaussian-weighted translation lowers the total squared
mismatch most. Every step is built with an invertibility margin of at least ``margin``, so the
result is a diffeomorphism however many steps it takes. All candidate steps of one iteration are
scored in one array operation.
"""

from __future__ import annotations

import numpy as np

from cdsp.data.warp import SLOPE, GaussianWarp
from cdsp.learn.options import WarpOptions

#: The smallest radius a step is given (scaled units, the motion's size is 1): a tinier correction
#: would be finer than the samples, and the certificate refuses radii below 1e-6.
MIN_RADIUS = 1e-3


def match(source: np.ndarray, target: np.ndarray, options: WarpOptions) -> GaussianWarp:
    """A warp with ``phi(source) ~ target`` (both of shape (n, d), scaled units), by the search of ``options``.

    A candidate step is refused where it would make the warp's Jacobian at a source point too
    compressive: the lower bound ``det J / |J|_F^(d-1)`` of its smallest singular value must stay at
    least ``options.min_singular_value``. The field in x is ``J^-1 f``, so this bounds how much the
    warp amplifies the latent field's velocity along the demonstrations (a warp that folds the plane
    to separate crossing demonstrations made it 1000 times the demonstrated speed at a few samples).
    """
    dim = source.shape[1]
    centres, vectors, radii = [], [], []
    current = source.copy()
    jac = np.broadcast_to(np.eye(dim), (len(source), dim, dim)).copy()
    det = np.ones(len(source))
    betas = np.asarray(options.betas)
    grid = np.linspace(0.0, 1.0, options.radii)
    for _ in range(options.steps):
        residual = target - current
        errors = np.sum(residual**2, axis=1)
        best_error, best = errors.sum(), None
        for p in np.argsort(errors)[::-1][: options.top]:
            v = betas[:, None] * residual[p]  # (B, d)
            bound = np.maximum(np.linalg.norm(v, axis=1) * SLOPE / (1.0 - options.margin), MIN_RADIUS)
            rho = bound[:, None] * (np.maximum(options.max_radius, 1.01 * bound) / bound)[:, None] ** grid  # (B, R)
            offset = current - current[p]
            k = np.exp(-np.sum(offset**2, axis=1)[None, None, :] / rho[..., None] ** 2)  # (B, R, n)
            moved = current + k[..., None] * v[:, None, None, :]
            error = np.sum((target - moved) ** 2, axis=(2, 3))
            error[~_conditioned(jac, det, offset, k, v, rho, options.min_singular_value)] = np.inf
            b, r = np.unravel_index(np.argmin(error), error.shape)
            if error[b, r] < best_error:
                best_error, best = error[b, r], (current[p].copy(), v[b], float(rho[b, r]))
        if best is None:
            break  # no step lowers the mismatch
        centre, vector, radius = best
        centres.append(centre), vectors.append(vector), radii.append(radius)
        k = np.exp(-np.sum((current - centre) ** 2, axis=1) / radius**2)
        grad = (-2.0 / radius**2) * k[:, None] * (current - centre)
        det = det * (1.0 + grad @ vector)
        jac = jac + vector[:, None] * np.einsum("ni,nij->nj", grad, jac)[:, None, :]
        current = current + k[:, None] * vector
    if not radii:
        return GaussianWarp.identity(dim)
    return GaussianWarp(np.array(centres), np.array(vectors), np.array(radii))


def _conditioned(jac: np.ndarray, det: np.ndarray, offset: np.ndarray, k: np.ndarray, v: np.ndarray, rho: np.ndarray,
                 floor: float) -> np.ndarray:  # fmt: skip
    """Which candidate steps (B, R) keep ``det J / |J|_F^(d-1) >= floor`` at every point.

    ``jac``, ``det``: the warp's Jacobian and its determinant at the points (n, d, d), (n,);
    ``offset``: the points minus the candidates' centre (n, d); ``k``: the candidates' weights
    at the points (B, R, n); ``v`` (B, d) and ``rho`` (B, R): their translations and radii.

    A step's gradient at a point is ``s offset`` with ``s = -2 k / rho^2``, so the new Jacobian is
    ``J + s v w^T`` with ``w = J^T offset``: its determinant is ``det J (1 + s offset . v)`` and its
    squared Frobenius norm ``|J|^2 + 2 s v^T J w + s^2 |v|^2 |w|^2``, all without a (d, d) product
    per candidate.
    """
    if floor <= 0:
        return np.ones(k.shape[:2], dtype=bool)
    dim = jac.shape[-1]
    s = (-2.0 / rho[..., None] ** 2) * k  # (B, R, n)
    w = np.einsum("ni,nij->nj", offset, jac)  # (n, d)
    new_det = det * (1.0 + s * (v @ offset.T)[:, None, :])
    vjw = np.einsum("bi,nij,nj->bn", v, jac, w)  # (B, n)
    squares = np.sum(jac**2, axis=(1, 2)) + 2.0 * s * vjw[:, None, :] + s**2 * (
        np.sum(v**2, axis=1)[:, None, None] * np.sum(w**2, axis=1)[None, None, :])  # fmt: skip
    return np.all(new_det >= floor * np.maximum(squares, 0.0) ** ((dim - 1) / 2), axis=-1)
