"""Greedy diffeomorphic matching: a :class:`~cdsp.data.warp.GaussianWarp` that moves source points onto targets.

Each step adds one Gaussian-weighted translation ``z -> z + exp(-|z - c|^2 / rho^2) v`` chosen
among candidates to lower the total squared mismatch most. Two searches propose candidates
(:attr:`~cdsp.learn.options.WarpOptions.search`):

- ``"worst-points"``, after Perrin and Schlehuber-Caissier (2016): centred on one of the worst-matched
  points, moving it a fraction ``beta`` of the way to its target, with radii above the
  invertibility bound;
- ``"pursuit"``: centred on any of up to ``pursuit_centres`` evenly spaced points, with ``radii``
  radii from ``pursuit_min_radius`` to ``max_radius``, each with the translation that minimises the
  mismatch of every point at once (least squares: ``v = sum k_i r_i / sum k_i^2`` for the weights
  ``k_i`` and residuals ``r_i``), shortened to the invertibility bound. The worst-points search
  moves one point and drags its neighbours along whatever their own residuals; where neighbouring
  residuals disagree (Sshape: 2 steps, mismatch 14.39 -> 14.28) no such step helps, while a
  translation that averages them does (100 steps, 14.39 -> 10.4);
- ``"both"``: each step the better of the two.

Every step keeps an invertibility margin of at least ``margin``, so the result is a
diffeomorphism however many steps it takes. All candidate steps of one search are scored in one
array operation.
"""

from __future__ import annotations

import numpy as np

from cdsp.data.warp import SLOPE, GaussianWarp
from cdsp.learn.options import WarpOptions

#: The smallest radius a step is given (scaled units, the motion's size is 1): a tinier correction
#: would be finer than the samples, and the certificate refuses radii below 1e-6.
MIN_RADIUS = 1e-3

_Step = tuple[np.ndarray, np.ndarray, float]  # centre, translation, radius


def match(source: np.ndarray, target: np.ndarray, options: WarpOptions) -> GaussianWarp:
    """A warp with ``phi(source) ~ target`` (both of shape (n, d), scaled units), by the search of ``options``.

    A candidate step is refused where it would make the warp's Jacobian at a source point too
    compressive: the lower bound ``det J / |J|_F^(d-1)`` of its smallest singular value must stay at
    least ``options.min_singular_value``. The field in x is ``J^-1 f``, so this bounds how much the
    warp amplifies the latent field's velocity along the demonstrations (a warp that folds the plane
    to separate crossing demonstrations made it 1000 times the demonstrated speed at a few samples).
    """
    dim = source.shape[1]
    steps: list[_Step] = []
    current = source.copy()
    jac = np.broadcast_to(np.eye(dim), (len(source), dim, dim)).copy()
    det = np.ones(len(source))
    pursuit = _PursuitSearch(len(source), options)
    searches = (_worst_point_step, pursuit) if options.search == "both" else (
        (_worst_point_step,) if options.search == "worst-points" else (pursuit,))  # fmt: skip
    for _ in range(options.steps):
        residual = target - current
        best_error, best = float(np.sum(residual**2)), None
        for search in searches:
            found = search(current, residual, jac, det, options)
            if found is not None and found[0] < best_error:
                best_error, best = found
        if best is None:
            break  # no step lowers the mismatch
        centre, vector, radius = best
        steps.append(best)
        k = np.exp(-np.sum((current - centre) ** 2, axis=1) / radius**2)
        grad = (-2.0 / radius**2) * k[:, None] * (current - centre)
        det = det * (1.0 + grad @ vector)
        jac = jac + vector[:, None] * np.einsum("ni,nij->nj", grad, jac)[:, None, :]
        current = current + k[:, None] * vector
    if not steps:
        return GaussianWarp.identity(dim)
    centres, vectors, radii = zip(*steps, strict=True)
    return GaussianWarp(np.array(centres), np.array(vectors), np.array(radii))


def _worst_point_step(current, residual, jac, det, options: WarpOptions) -> tuple[float, _Step] | None:
    """The best step centred on one of the ``top`` worst-matched points (mismatch after it, step), or None."""
    errors = np.sum(residual**2, axis=1)
    betas = np.asarray(options.betas)
    grid = np.linspace(0.0, 1.0, options.radii)
    best_error, best = np.inf, None
    for p in np.argsort(errors)[::-1][: options.top]:
        v = betas[:, None] * residual[p]  # (B, d)
        bound = np.maximum(np.linalg.norm(v, axis=1) * SLOPE / (1.0 - options.margin), MIN_RADIUS)
        rho = bound[:, None] * (np.maximum(options.max_radius, 1.01 * bound) / bound)[:, None] ** grid  # (B, R)
        offset = current - current[p]
        k = np.exp(-np.sum(offset**2, axis=1)[None, None, :] / rho[..., None] ** 2)  # (B, R, n)
        moved = current + k[..., None] * v[:, None, None, :]
        error = np.sum((current + residual - moved) ** 2, axis=(2, 3))
        error[~_conditioned(jac, det, offset, k, v, rho, options.min_singular_value)] = np.inf
        b, r = np.unravel_index(np.argmin(error), error.shape)
        if error[b, r] < best_error:
            best_error, best = float(error[b, r]), (current[p].copy(), v[b].copy(), float(rho[b, r]))
    return None if best is None else (best_error, best)


class _PursuitSearch:
    """The pursuit search's step (called like :func:`_worst_point_step`), with its weights' buffer kept between steps.

    Its cost is the weights of every candidate at every point, ``centres x radii x points``
    exponentials a step (2.9 million for 256 x 16 on LASA's 701 matched points). They are computed
    in place in one buffer allocated once (a fresh 23 MB array each step spent more time on page
    faults than on the exponentials), from squared distances expanded as ``|c|^2 + |z|^2 - 2 c.z``,
    and the weighted residual sums are one matrix product: about 4 times faster than the broadcast
    differences and ``einsum`` it replaced, with the same candidates and scores (to rounding).
    """

    def __init__(self, n_points: int, options: WarpOptions):
        self.every = max(1, -(-n_points // options.pursuit_centres))  # centres: every k-th point
        smallest = max(options.pursuit_min_radius, MIN_RADIUS)
        self.rho = smallest * (options.max_radius / smallest) ** np.linspace(0.0, 1.0, options.radii)  # (R,)
        used = options.search != "worst-points"
        self.weights = np.empty((-(-n_points // self.every), options.radii, n_points) if used else (0, 0, 0))

    def __call__(self, current, residual, jac, det, options: WarpOptions) -> tuple[float, _Step] | None:
        """The step whose least-squares translation lowers the mismatch most (mismatch after it, step), or None."""
        rho, centres = self.rho, current[:: self.every]  # (C, d)
        squares = np.sum(current**2, axis=1)
        distance = np.maximum(squares[:: self.every, None] + squares[None] - 2.0 * centres @ current.T, 0.0)  # (C, n)
        k = self.weights
        np.multiply(distance[:, None, :], (-1.0 / rho**2)[None, :, None], out=k)
        np.exp(k, out=k)  # (C, R, n)
        s = k @ residual  # (C, R, d)
        q = np.maximum(np.einsum("crn,crn->cr", k, k), 1e-300)  # (C, R)
        v = s / q[..., None]
        length = np.linalg.norm(v, axis=-1)
        v = v * np.minimum(1.0, (1.0 - options.margin) * rho / SLOPE / np.maximum(length, 1e-300))[..., None]
        gain = 2.0 * np.sum(v * s, axis=-1) - np.sum(v**2, axis=-1) * q  # the mismatch's decrease
        total = float(np.sum(residual**2))
        for index in np.argsort(gain, axis=None)[::-1][: options.pursuit_tries]:
            c, r = np.unravel_index(index, gain.shape)
            if not gain[c, r] > 0:
                return None
            offset, weights, radius = current - centres[c], k[c, r][None, None, :], np.array([[rho[r]]])
            for fraction in 0.5 ** np.arange(options.pursuit_halvings + 1):  # shorter steps compress less
                vector = fraction * v[c, r]
                if _conditioned(jac, det, offset, weights, vector[None, :], radius, options.min_singular_value)[0, 0]:
                    after = total - float(2.0 * vector @ s[c, r] - (vector @ vector) * q[c, r])
                    return after, (centres[c].copy(), vector, float(rho[r]))
        return None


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
