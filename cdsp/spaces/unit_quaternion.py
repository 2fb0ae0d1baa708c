"""Unit quaternions S^3 (rotations): the chart of orientation primitives.

The chart at a goal ``q*`` is the rotation vector ``e = 2 log(conj(q*) q)`` (the rotation from
the goal to ``q``, in the goal's frame, on the shortest arc); its inverse ``q = q* exp(e / 2)``
is unit by construction. An orientation field lives in this tangent space with its
equilibrium at ``e = 0``, so the rollout loop integrates it on ``e``; a goal change moves the
chart, not the field. Pushes are world-frame rotation vectors applied on the left.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError, QuaternionError
from cdsp.spaces import quaternion as quat

#: The goal in the tangent coordinates: e = 0.
ORIGIN = np.zeros(3)
ORIGIN.setflags(write=False)


class UnitQuaternionSpace:
    """Unit quaternions (w, x, y, z) with the chart at a goal."""

    #: The tangent space's dimension, and what the loop's coordinates are called in messages.
    dim = 3
    coordinate_name = "e"

    # --- argument checks ------------------------------------------------------------------
    def check_states(self, value: Any, name: str) -> np.ndarray:
        """Unit quaternions of shape (4,) or (n, 4).

        Raises:
            ParameterError: not unit, NaN/inf, not numbers or another shape (naming ``name``).
        """
        q = _unit(value, name)
        if q.ndim not in (1, 2):
            raise ParameterError(f"expected {name} of shape (4,) or (n, 4), got {q.shape}")
        return q

    def check_goal(self, value: Any, name: str) -> np.ndarray:
        """One unit quaternion of shape (4,) (ParameterError otherwise)."""
        q = _unit(value, name)
        if q.shape != (4,):
            raise ParameterError(f"{name} must be one quaternion of shape (4,), got {q.shape}")
        return q

    def check_push(self, value: Any, name: str) -> np.ndarray:
        """One finite world-frame rotation vector of shape (3,) [rad] (ParameterError otherwise)."""
        try:
            push = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be a rotation vector of 3 numbers, got {value!r}") from None
        if push.shape != (3,) or not np.all(np.isfinite(push)):
            raise ParameterError(f"{name} must be a finite rotation vector of shape (3,), got {push.shape}")
        return push

    # --- the chart ------------------------------------------------------------------------
    def to_tangent(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``e = 2 log(conj(q*) q)`` on the shortest arc [rad], shape (..., 3)."""
        return quat.to_rotation_vector(quat.multiply(quat.conjugate(goal), q))

    def from_tangent(self, e: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``q = q* exp(e / 2)``, shape (..., 4)."""
        return quat.multiply(goal, quat.exp(0.5 * e))

    def apply_push(self, q: np.ndarray, push: np.ndarray) -> np.ndarray:
        """The orientations turned by the world-frame rotation vector ``push``."""
        return quat.multiply(quat.from_rotation_vector(push), q)

    def distance(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The rotation angle between ``q`` and the goal per state [rad] (shortest arc)."""
        return np.asarray(quat.distance(q, goal))

    # --- the coordinates the rollout loop integrates the field in ---------------------------
    def to_field(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The field's coordinates: the tangent ``e`` at the goal."""
        return self.to_tangent(q, goal)

    def from_field(self, e: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Orientations from the tangent at the goal."""
        return self.from_tangent(e, goal)

    def field_goal(self, goal: np.ndarray) -> np.ndarray:
        """The goal in the field's coordinates: ``e = 0``, whatever the goal."""
        return ORIGIN

    def field_within(self, e: np.ndarray, anchor: np.ndarray, tol: float) -> bool:
        """Whether every tangent ``e`` is within ``tol`` [rad] of the goal (``|e|`` is the angle; ``until_converged``)."""
        return bool(np.linalg.norm(e - anchor, axis=-1).max() <= tol)


def _unit(value: Any, name: str) -> np.ndarray:
    try:
        return quat.check_unit(value, name)
    except QuaternionError as exc:
        raise ParameterError(str(exc)) from None
