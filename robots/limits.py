"""Joint limits of an arm: positions, velocities, accelerations, and what a trajectory breaks."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError


@dataclasses.dataclass(frozen=True, eq=False)
class JointLimits:
    """Limits of the joints of one arm, in configuration order.

    Attributes:
        names: joint names, e.g. ``("right_s0", ...)``; n of them.
        lower: shape (n,) [rad].
        upper: shape (n,) [rad].
        velocity: shape (n,) [rad/s], symmetric (``|qdot| <= velocity``).
        acceleration: shape (n,) [rad/s^2], symmetric.
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self) -> None:
        for field in ("lower", "upper", "velocity", "acceleration"):
            value = np.array(getattr(self, field), dtype=np.float64)
            if value.shape != (len(self.names),) or not np.all(np.isfinite(value)):
                raise ParameterError(
                    f"joint limit {field!r} must be a finite vector of shape ({len(self.names)},), got {value.shape}"
                )
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        if np.any(self.lower >= self.upper):
            raise ParameterError("every lower position limit must be below the upper one")
        for field in ("velocity", "acceleration"):
            if np.any(getattr(self, field) <= 0):
                raise ParameterError(f"{field} limits must be positive, got {getattr(self, field)}")

    def violations(self, q: Any, qdot: Any | None = None, *, atol: float = 1e-9) -> list[str]:
        """Describe every limit that ``q`` (and ``qdot``) break; empty when all hold.

        Args:
            q: shape (n,) or (m, n) [rad].
            qdot: same shape [rad/s], optional.
            atol: tolerance [rad, rad/s].
        """
        out = []
        q = np.atleast_2d(q)
        for j, name in enumerate(self.names):
            low, high = q[:, j].min(), q[:, j].max()
            if low < self.lower[j] - atol or high > self.upper[j] + atol:
                out.append(f"{name} position in [{low:.4f}, {high:.4f}], limits [{self.lower[j]:.4f}, {self.upper[j]:.4f}] rad")
        if qdot is not None:
            speed = np.abs(np.atleast_2d(qdot)).max(axis=0)
            for j, name in enumerate(self.names):
                if speed[j] > self.velocity[j] + atol:
                    out.append(f"{name} speed {speed[j]:.4f} > limit {self.velocity[j]:.4f} rad/s")
        return out
