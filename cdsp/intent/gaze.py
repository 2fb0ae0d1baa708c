"""Prior over the candidate goals from gaze (seed chapter 3, section 3.3).

Given a gaze heat map over the image and the objects' boxes in its pixels, the prior mass of
each object is proportional to the gaze density inside its box; with a 3-D gaze ray, to a
Gaussian of the angle between the ray and the direction to the object. ``floor`` keeps every
object possible, so that a misleading gaze can be overruled by the motion. With no gaze the
prior is uniform.
"""

from __future__ import annotations

import numpy as np

from cdsp.exceptions import ParameterError

#: Share of the prior spread evenly over the objects (the rest follows the gaze).
DEFAULT_FLOOR = 0.05


def uniform_prior(n_goals: int) -> np.ndarray:
    """The prior when no gaze is available, shape (n_goals,)."""
    if n_goals < 1:
        raise ParameterError(f"expected at least one candidate goal, got {n_goals}")
    return np.full(n_goals, 1.0 / n_goals)


def _mix(mass: np.ndarray, floor: float) -> np.ndarray:
    if not 0.0 <= floor <= 1.0:
        raise ParameterError(f"floor must be in [0, 1], got {floor}")
    total = mass.sum()
    if not total > 0:
        return uniform_prior(len(mass))
    return (1.0 - floor) * mass / total + floor / len(mass)


def prior_from_heatmap(heatmap, boxes, *, floor: float = DEFAULT_FLOOR) -> np.ndarray:
    """Prior from a gaze heat map and object boxes.

    Args:
        heatmap: non-negative gaze density, shape (rows, cols).
        boxes: shape (k, 4): (col0, row0, col1, row1) in heat-map pixels (clipped to the map).
        floor: share of the prior spread evenly.

    Returns:
        shape (k,), sums to 1.
    """
    heat = np.asarray(heatmap, dtype=np.float64)
    boxes = np.asarray(boxes, dtype=np.float64)
    if heat.ndim != 2 or not np.all(np.isfinite(heat)) or np.any(heat < 0):
        raise ParameterError(f"expected a finite non-negative heat map of shape (rows, cols), got {heat.shape}")
    if boxes.ndim != 2 or boxes.shape[1] != 4 or len(boxes) == 0 or not np.all(np.isfinite(boxes)):
        raise ParameterError(f"expected finite boxes of shape (k, 4) with k >= 1, got {boxes.shape}")
    rows, cols = heat.shape
    mass = np.empty(len(boxes))
    for i, (c0, r0, c1, r1) in enumerate(boxes):
        c0, c1 = int(np.clip(np.floor(c0), 0, cols)), int(np.clip(np.ceil(c1), 0, cols))
        r0, r1 = int(np.clip(np.floor(r0), 0, rows)), int(np.clip(np.ceil(r1), 0, rows))
        mass[i] = heat[r0:r1, c0:c1].sum()
    return _mix(mass, floor)


def prior_from_ray(origin, direction, goals, *, angular_std: float = 0.1, floor: float = DEFAULT_FLOOR) -> np.ndarray:
    """Prior from a 3-D gaze ray: Gaussian in the angle [rad] between the ray and each object."""
    origin = np.asarray(origin, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    goals = np.atleast_2d(np.asarray(goals, dtype=np.float64))
    if origin.shape != (3,) or direction.shape != (3,) or not np.linalg.norm(direction) > 0:
        raise ParameterError("expected a gaze origin and a non-zero direction of shape (3,)")
    if goals.shape[1] != 3 or len(goals) == 0:
        raise ParameterError(f"expected goals of shape (k, 3) with k >= 1, got {goals.shape}")
    to_goal = goals - origin
    cos = to_goal @ direction / (np.linalg.norm(to_goal, axis=1) * np.linalg.norm(direction))
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    return _mix(np.exp(-0.5 * (angle / angular_std) ** 2), floor)
