"""R^d seen through a diffeomorphism: the chart of ``cdsp-warp`` primitives.

The rollout loop integrates a warped primitive's latent field in the latent coordinates
``y = goal + L (phi((x - goal) / L) - phi(0))`` (:mod:`cdsp.data.warp`), where it is a certified
constant-metric field, and maps states back with ``phi^-1``. Explicit Euler under the latent
field's step limit then shrinks ``|y - goal|_M`` at every step, exactly as for a plain ``cdsp``
model, and so ``x`` converges to the goal: the discrete rollout keeps the certificate, which an
Euler step on ``x`` itself would only approximate. Pushes act on ``x``; a goal change moves the
chart with the goal (the field is translated).
"""

from __future__ import annotations

import numpy as np

from cdsp.data.warp import GaussianWarp
from cdsp.spaces.euclidean import EuclideanSpace

#: See :meth:`WarpedSpace.field_within`.
LOOK_FACTOR = 4.0


class WarpedSpace(EuclideanSpace):
    """R^d with the chart ``x -> goal + L (phi((x - goal) / L) - phi(0))`` at a goal.

    Args:
        warp: ``phi``, on dimensionless coordinates.
        length_scale: L [data units].
    """

    coordinate_name = "y (the warped coordinates of x)"

    def __init__(self, warp: GaussianWarp, length_scale: float) -> None:
        super().__init__(warp.dim)
        self.warp = warp
        self.length_scale = float(length_scale)
        self.origin, jac = warp.at_origin
        self._goal_gain = float(np.linalg.norm(jac, 2))

    def to_field(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The latent coordinates of states ``x`` (d,) or (n, d)."""
        z = np.atleast_2d((x - goal) / self.length_scale)
        y = goal + self.length_scale * (self.warp(z) - self.origin)
        return y.reshape(np.shape(x))

    def from_field(self, y: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """States from latent coordinates (``phi^-1``)."""
        w = np.atleast_2d((y - goal) / self.length_scale + self.origin)
        x = goal + self.length_scale * self.warp.inverse(w)
        return x.reshape(np.shape(y))

    def jacobian(self, x: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent coordinates of states ``x`` (n, d) and ``dy/dx = J_phi(z)``, shape (n, d, d)."""
        y, jac = self.warp.with_jacobian((x - goal) / self.length_scale)
        return goal + self.length_scale * (y - self.origin), jac

    def field_within(self, y: np.ndarray, goal: np.ndarray, tol: float) -> bool:
        """Whether every state, given in latent coordinates, is within ``tol`` of the goal in x.

        ``phi^-1`` is only evaluated once every latent distance is within :data:`LOOK_FACTOR` times
        ``|J_phi(0)|`` of ``tol`` (near the goal ``|y - goal| ~ |J_phi(0) (x - goal)|``): until then a
        state is far from the goal in x too, and the rollout goes on. The decision to stop is
        always taken on x itself.
        """
        if np.any(np.linalg.norm(y - goal, axis=-1) > LOOK_FACTOR * self._goal_gain * tol):
            return False
        return bool(np.all(np.linalg.norm(self.from_field(y, goal) - goal, axis=-1) <= tol))
