"""Euclidean space R^d: the chart of position primitives.

The tangent space at the goal is R^d itself, ``e = x - goal``. A position field is translated
with its goal (``f_goal(x) = f(x - goal)``), so the rollout loop integrates it on the state
``x`` itself (:meth:`EuclideanSpace.to_field` is the identity): the field takes ``x - goal``
inside, where its scaling needs it, and taking it in the loop as well would round differently.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError


class EuclideanSpace:
    """R^d with its chart at a goal.

    Args:
        dim: d.
    """

    #: What the loop's coordinates are called in messages.
    coordinate_name = "x"

    def __init__(self, dim: int) -> None:
        self.dim = int(dim)

    def _numbers(self, value: Any, name: str) -> np.ndarray:
        try:
            return np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be numbers of shape ({self.dim},), got {value!r}") from None

    # --- argument checks ------------------------------------------------------------------
    def check_states(self, value: Any, name: str) -> np.ndarray:
        """States of shape (d,) or (n, d), finite.

        Raises:
            ParameterError: another shape, not numbers, or NaN/inf (the message names ``name``).
        """
        x = self._numbers(value, name)
        if x.shape[-1:] != (self.dim,) or x.ndim not in (1, 2):
            raise ParameterError(f"expected {name} of shape ({self.dim},) or (n, {self.dim}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"{name} contains NaN or inf")
        return x

    def check_goal(self, value: Any, name: str) -> np.ndarray:
        """One finite goal of shape (d,) (ParameterError otherwise)."""
        goal = self._numbers(value, name)
        if goal.shape != (self.dim,) or not np.all(np.isfinite(goal)):
            raise ParameterError(f"{name} must be a finite vector of shape ({self.dim},), got {goal.shape}")
        return goal

    def check_push(self, value: Any, name: str) -> np.ndarray:
        """One finite displacement of shape (d,) (ParameterError otherwise)."""
        return self.check_goal(value, name)

    # --- the chart ------------------------------------------------------------------------
    def to_tangent(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``e = x - goal``."""
        return x - goal

    def from_tangent(self, e: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``x = goal + e``."""
        return e + goal

    def apply_push(self, x: np.ndarray, push: np.ndarray) -> np.ndarray:
        """The states displaced by ``push`` (a new array)."""
        return x + push

    def distance(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``|x - goal|`` per state (the convergence test's distance)."""
        return np.linalg.norm(x - goal, axis=-1)

    # --- the coordinates the rollout loop integrates the field in ---------------------------
    def to_field(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The field's coordinates of states ``x``: ``x`` itself (the field moves with the goal)."""
        return x

    def from_field(self, y: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """States from the field's coordinates: ``y`` itself."""
        return y

    def field_goal(self, goal: np.ndarray) -> np.ndarray:
        """The goal in the field's coordinates: the goal itself."""
        return goal

    def field_within(self, y: np.ndarray, anchor: np.ndarray, tol: float) -> bool:
        """Whether every state, given in the field's coordinates, is within ``tol`` of the goal (``until_converged``)."""
        return bool(np.linalg.norm(y - anchor, axis=-1).max() <= tol)
