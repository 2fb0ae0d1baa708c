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


def match(source: np.ndarray, target: np.ndarray, options: WarpOptions) -> GaussianWarp:
    """A warp with ``phi(source) ~ target`` (both of shape (n, d), scaled units), by the search of ``options``."""
    dim = source.shape[1]
    centres, vectors, radii = [], [], []
    current = source.copy()
    betas = np.asarray(options.betas)
    for _ in range(options.steps):
        residual = target - current
        errors = np.sum(residual**2, axis=1)
        best_error, best = errors.sum(), None
        for p in np.argsort(errors)[::-1][: options.top]:
            v = betas[:, None] * residual[p]  # (B, d)
            bound = np.maximum(np.linalg.norm(v, axis=1) * SLOPE / (1.0 - options.margin), 1e-12)
            steps = np.linspace(0.0, 1.0, options.radii)
            rho = bound[:, None] * (np.maximum(options.max_radius, 1.01 * bound) / bound)[:, None] ** steps  # (B, R)
            k = np.exp(-np.sum((current - current[p]) ** 2, axis=1)[None, None, :] / rho[..., None] ** 2)  # (B, R, n)
            moved = current + k[..., None] * v[:, None, None, :]
            error = np.sum((target - moved) ** 2, axis=(2, 3))
            b, r = np.unravel_index(np.argmin(error), error.shape)
            if error[b, r] < best_error:
                best_error, best = error[b, r], (current[p].copy(), v[b], float(rho[b, r]))
        if best is None:
            break  # no step lowers the mismatch
        centre, vector, radius = best
        centres.append(centre), vectors.append(vector), radii.append(radius)
        current = current + np.exp(-np.sum((current - centre) ** 2, axis=1) / radius**2)[:, None] * vector
    if not radii:
        return GaussianWarp.identity(dim)
    return GaussianWarp(np.array(centres), np.array(vectors), np.array(radii))
