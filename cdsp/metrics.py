"""Reproduction metrics, defined exactly as the benchmarks and the peers' figures use them
(docs/benchmarks.md#metrics), and one timing-free orientation error (:func:`orientation_path_error`).

All functions take row-major trajectories, shape (n, d), and return a Python float in the
units of the inputs (areas in units squared).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdsp._extras import require
from cdsp.exceptions import MetricInputError, QuaternionError
from cdsp.spaces import quaternion as quat


def _as_array(name: str, value: Any) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MetricInputError(f"{name} must be numeric: {exc}", argument=name) from None


def _check_finite(name: str, array: np.ndarray) -> None:
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        where = tuple(bad[0])
        kind = "NaN" if np.isnan(array[where]) else "inf"
        unit = "sample" if array.ndim == 2 else "entry"
        raise MetricInputError(f"{name} contains {kind} at {unit} {where[0]}", argument=name)


def _as_trajectory(name: str, value: Any, *, dims: tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (n, d), n >= 1, or raise."""
    array = _as_array(name, value)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise MetricInputError(
            f"expected {name} of shape (n, d) with n >= 1, got {array.shape}", argument=name
        )
    if dims is not None and array.shape[1] not in dims:
        raise MetricInputError(
            f"expected {name} of shape (n, d) with d in {dims}, got {array.shape}",
            argument=name,
        )
    _check_finite(name, array)
    return array


def _check_same_shape(name_a: str, a: np.ndarray, name_b: str, b: np.ndarray) -> None:
    if a.shape != b.shape:
        raise MetricInputError(
            f"expected {name_b} of shape {a.shape} like {name_a}, got {b.shape}", argument=name_b
        )


def swept_error_area(demo_x: np.ndarray, repro_x: np.ndarray) -> float:
    """Swept error area between a demonstration and its time-aligned reproduction.

    Khansari-Zadeh & Billard (CLF-DM, eq. 14): the sum over t of the area of the
    quadrilateral :math:`(d_t, d_{t+1}, r_{t+1}, r_t)`.

    - 2-D: the shoelace area of each quadrilateral,
      :math:`\\frac12 |\\sum_i (x_i y_{i+1} - x_{i+1} y_i)|` over its four corners in order
      (a self-intersecting quadrilateral counts its signed lobes against each other).
    - 3-D: each quadrilateral is split into the triangles :math:`(d_t, d_{t+1}, r_{t+1})` and
      :math:`(d_t, r_{t+1}, r_t)`, and their areas :math:`\\frac12 |u \\times v|` are added.

    Args:
        demo_x: Demonstration positions, shape (n, d), d in (2, 3), n >= 2.
        repro_x: Reproduction positions sampled at the same times, shape (n, d).

    Returns:
        The swept error area [units^2, e.g. mm^2].

    Raises:
        MetricInputError: Wrong shapes, mismatched shapes, fewer than 2 samples, NaN or inf.
    """
    d = _as_trajectory("demo_x", demo_x, dims=(2, 3))
    r = _as_trajectory("repro_x", repro_x, dims=(2, 3))
    _check_same_shape("demo_x", d, "repro_x", r)
    if d.shape[0] < 2:
        raise MetricInputError(
            f"expected at least 2 samples for an area, got {d.shape[0]}", argument="demo_x"
        )
    p0, p1, p2, p3 = d[:-1], d[1:], r[1:], r[:-1]
    if d.shape[1] == 2:
        corners = np.stack([p0, p1, p2, p3], axis=1)  # (n-1, 4, 2)
        x, y = corners[..., 0], corners[..., 1]
        twice = np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
        return float(0.5 * np.abs(twice).sum())
    first = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    second = np.linalg.norm(np.cross(p2 - p0, p3 - p0), axis=1)
    return float(0.5 * (first.sum() + second.sum()))


def velocity_rmse(v_pred: np.ndarray, v_true: np.ndarray) -> float:
    """Root mean squared velocity error, :math:`\\sqrt{\\frac1n \\sum_i |v_i - \\hat v_i|^2}`.

    The squared error of a sample is summed over the d coordinates, then averaged over
    the n samples.

    Args:
        v_pred: Predicted velocities f(x_i), shape (n, d) [units/s].
        v_true: Demonstrated velocities at the same samples, shape (n, d) [units/s].

    Returns:
        The RMSE [units/s, e.g. mm/s].

    Raises:
        MetricInputError: Wrong or mismatched shapes, NaN or inf.
    """
    p = _as_trajectory("v_pred", v_pred)
    q = _as_trajectory("v_true", v_true)
    _check_same_shape("v_pred", p, "v_true", q)
    return float(np.sqrt(np.mean(np.sum((p - q) ** 2, axis=1))))


def dtw_distance(a: np.ndarray, b: np.ndarray, step: int = 10) -> float:
    """Dynamic time warping distance between two trajectories.

    Both trajectories are subsampled to every ``step``-th sample (``a[::step]``: 100 points
    of a 1000-sample LASA motion), the local cost is the Euclidean distance between points,
    and the result is the plain sum of local costs along the optimal warping path, with
    both ends matched. That sum is what dtw-python returns as ``distance`` for the
    ``symmetric1`` step pattern (every step, diagonal included, has weight 1); its default,
    ``symmetric2``, would count diagonal steps twice.

    Args:
        a: First trajectory, shape (n, d).
        b: Second trajectory, shape (m, d); the lengths may differ.
        step: Subsampling stride, >= 1.

    Returns:
        The DTW distance [units, e.g. mm].

    Raises:
        MetricInputError: Wrong shapes, different d, NaN or inf, or a bad ``step``.
        MissingExtraError: dtw-python (the ``bench`` extra) is not installed.
    """
    a = _as_trajectory("a", a)
    b = _as_trajectory("b", b)
    if a.shape[1] != b.shape[1]:
        raise MetricInputError(
            f"expected b of shape (m, {a.shape[1]}) like a {a.shape}, got {b.shape}",
            argument="b",
        )
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise MetricInputError(
            f"expected step to be an integer >= 1, got {step!r}", argument="step"
        )
    dtw = _dtw("cdsp.metrics.dtw_distance")
    alignment = dtw.dtw(
        a[::step], b[::step], dist_method="euclidean", step_pattern=dtw.symmetric1, distance_only=True
    )
    return float(alignment.distance)


def orientation_path_error(q_a: Any, q_b: Any, step: int = 1) -> float:
    """Mean angle between two quaternion sequences after dynamic time warping [rad].

    The time-aligned log quaternion error (``docs/benchmarks.md#metrics``) counts timing:
    a reproduction that turns along the demonstrated path but early or late is charged for
    it. This error aligns the two sequences first, with the same DTW as
    :func:`dtw_distance` (``symmetric1``, both ends matched) on the local cost
    ``2 |log(q_a conj(q_b))|``, and returns the mean local cost along the warping path:
    how far apart the two paths of orientations are, whatever their timing. It is never
    larger than the time-aligned error of two sequences of the same length.

    Args:
        q_a: unit quaternions (w, x, y, z), shape (n, 4).
        q_b: unit quaternions, shape (m, 4); the lengths may differ.
        step: compare every ``step``-th sample (the cost matrix has n m / step^2 entries).

    Raises:
        MetricInputError: wrong shapes, NaN or inf, quaternions that are not unit, or a bad
            ``step``.
        MissingExtraError: dtw-python (the ``bench`` extra) is not installed.
    """
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise MetricInputError(f"expected step to be an integer >= 1, got {step!r}", argument="step")
    sequences = []
    for name, value in (("q_a", q_a), ("q_b", q_b)):
        q = _as_trajectory(name, value, dims=(4,))
        try:
            sequences.append(quat.check_unit(q))
        except QuaternionError as error:
            raise MetricInputError(f"{name}: {error}", argument=name) from error
    a, b = sequences[0][::step], sequences[1][::step]
    cost = quat.distance(a[:, None, :], b[None, :, :])
    dtw = _dtw("cdsp.metrics.orientation_path_error")
    alignment = dtw.dtw(cost, step_pattern=dtw.symmetric1)
    return float(alignment.distance / len(alignment.index1))


def _dtw(what: str) -> Any:
    # DTW is a benchmark score: dtw-python comes with the bench extra, not the learning core.
    return require("dtw", "bench", what)


def final_distance(x: np.ndarray, goal: np.ndarray) -> float:
    """Euclidean distance from the last position of a trajectory to a goal.

    Args:
        x: A trajectory, shape (n, d) (its last row is used), or one position, shape (d,).
        goal: The goal, shape (d,).

    Returns:
        :math:`|x_{n-1} - x^*|` [units].

    Raises:
        MetricInputError: Wrong or mismatched shapes, NaN or inf.
    """
    g = _as_array("goal", goal)
    if g.ndim != 1 or g.size < 1:
        raise MetricInputError(f"expected goal of shape (d,), got {g.shape}", argument="goal")
    _check_finite("goal", g)
    p = _as_array("x", x)
    d = g.shape[0]
    if p.shape != (d,) and (p.ndim != 2 or p.shape[0] < 1 or p.shape[1] != d):
        raise MetricInputError(
            f"expected x of shape (n, {d}) or ({d},) like goal, got {p.shape}", argument="x"
        )
    _check_finite("x", p)
    return float(np.linalg.norm(np.atleast_2d(p)[-1] - g))
