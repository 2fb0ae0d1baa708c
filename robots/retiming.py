"""Offline execution: a joint path, time-parameterised under velocity and acceleration limits.

A reproduction (for example the joint angles of a :class:`robots.playback.PlaybackReport`)
is a geometric path in joint space. :func:`retime` hands it to toppra (time-optimal path
parameterisation by reachability analysis) with Baxter's joint velocity and acceleration
limits and returns the fastest trajectory along the same path that keeps both.

toppra's ``ParametrizeConstAccel`` is used: measured during development
(docs/design.md#the-baxter-control-tick), ``ParametrizeSpline``
overshot the acceleration limit by 7 % on these paths, while constant acceleration between
grid points respects it. The path is a cubic spline through waypoints picked along the
path's arc length, with near-duplicate samples (a converged rollout ends with many) dropped.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from cdsp.exceptions import ParameterError, SolverError
from robots.baxter import JointLimits

# toppra logs every solve at INFO level through the root configuration of some callers.
logging.getLogger("toppra").setLevel(logging.WARNING)


_MAX_TIGHTENINGS = 5


def _solve(path: toppra.SplineInterpolator, limits: JointLimits, scale: float, grid: np.ndarray | None) -> Any:
    vlim = scale * np.column_stack([-limits.velocity, limits.velocity])
    alim = scale * np.column_stack([-limits.acceleration, limits.acceleration])
    constraints = [
        toppra.constraint.JointVelocityConstraint(vlim),
        toppra.constraint.JointAccelerationConstraint(alim),
    ]
    solver = toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    trajectory = solver.compute_trajectory(0.0, 0.0)
    if trajectory is None:
        raise SolverError("toppra found no time parameterisation of the joint path", status="infeasible", iterations=0)
    return trajectory


@dataclasses.dataclass(frozen=True, eq=False)
class RetimedPath:
    """A time-parameterised joint trajectory sampled at a fixed step.

    Attributes:
        duration: [s], the time toppra needs for the path under the limits.
        t: shape (m,) [s].
        q: shape (m, 7) [rad].
        qdot: shape (m, 7) [rad/s].
        qddot: shape (m, 7) [rad/s^2].
        waypoints: shape (k, 7) [rad], the path's waypoints given to toppra.
        compute_seconds: wall time of the toppra solve(s) and checks [s].
        limit_scale: the factor finally applied to the limits (``safety``, tightened when
            toppra's first result overshot between its grid points).
    """

    duration: float
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    waypoints: np.ndarray
    compute_seconds: float
    limit_scale: float


def path_waypoints(q_path: Any, *, max_waypoints: int = 60, min_step: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints along a joint path, evenly spaced in arc length.

    Args:
        q_path: shape (n, d) [rad].
        max_waypoints: at most this many waypoints are kept.
        min_step: [rad], samples closer than this to the previous kept one are dropped.

    Returns:
        ``(s (k,), waypoints (k, d))`` with ``s`` the normalised arc length in [0, 1].

    Raises:
        ParameterError: a path of the wrong shape, with NaN, or shorter than ``min_step``.
    """
    q_path = np.asarray(q_path, dtype=np.float64)
    if q_path.ndim != 2 or len(q_path) < 2 or not np.all(np.isfinite(q_path)):
        raise ParameterError(f"a joint path must be a finite array of shape (n >= 2, d), got {q_path.shape}")
    kept = [0]
    for i in range(1, len(q_path)):
        if np.linalg.norm(q_path[i] - q_path[kept[-1]]) >= min_step:
            kept.append(i)
    if len(kept) < 2:
        raise ParameterError(f"the joint path moves less than {min_step} rad: nothing to time-parameterise")
    kept[-1] = len(q_path) - 1  # the path ends where it ends (the settling samples are dropped)
    points = q_path[kept]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    # Resample evenly along the arc length (a spline through every 10 ms sample would wiggle).
    k = int(min(max_waypoints, len(points)))
    targets = np.linspace(0.0, arc[-1], k)
    indices = np.unique(np.searchsorted(arc, targets).clip(0, len(points) - 1))
    indices[-1] = len(points) - 1
    waypoints = points[indices]
    s = arc[indices] / arc[-1]
    return s, waypoints


def retime(
    q_path: Any,
    limits: JointLimits,
    *,
    sample_dt: float = 0.01,
    max_waypoints: int = 60,
    gridpoints: int | None = None,
    safety: float = 1.0,
) -> RetimedPath:
    """Time-optimal trajectory along ``q_path`` under the joint velocity and acceleration limits.

    Args:
        q_path: shape (n, 7) [rad], a joint path (e.g. ``report.q``).
        limits: the arm's limits (``velocity`` and ``acceleration`` are used).
        sample_dt: [s] step of the returned samples.
        max_waypoints: spline waypoints taken along the path.
        gridpoints: toppra's grid size (default: toppra's choice from the path).
        safety: scale in (0, 1] applied to both limits.

    Returns:
        The :class:`RetimedPath`, starting and ending at rest.

    Raises:
        ParameterError: bad path or options.
        SolverError: toppra found no parameterisation.
    """
    if not 0 < safety <= 1 or not (np.isfinite(sample_dt) and sample_dt > 0):
        raise ParameterError(f"safety must be in (0, 1] and sample_dt > 0, got {safety}, {sample_dt}")
    s, waypoints = path_waypoints(q_path, max_waypoints=max_waypoints)
    if waypoints.shape[1] != len(limits.names):
        raise ParameterError(f"the path has {waypoints.shape[1]} joints, the limits {len(limits.names)}")
    start = time.perf_counter()
    path = toppra.SplineInterpolator(s, waypoints, bc_type="not-a-knot")
    grid = None if gridpoints is None else np.linspace(0.0, 1.0, int(gridpoints))
    # toppra enforces the limits at its grid points; between them the path's curvature can
    # push the acceleration a few per cent over (measured up to 19 %). Check the result every
    # 0.5 ms and, if it overshoots, solve again with limits tightened by the overshoot.
    scale = float(safety)
    for _ in range(_MAX_TIGHTENINGS):
        trajectory = _solve(path, limits, scale, grid)
        fine = np.linspace(0.0, trajectory.duration, max(2, int(np.ceil(trajectory.duration / 5e-4)) + 1))
        ratio = max(
            float((np.abs(trajectory(fine, 1)) / limits.velocity).max()),
            float((np.abs(trajectory(fine, 2)) / limits.acceleration).max()),
        )
        if ratio <= 1.0:
            break
        scale = scale / ratio * 0.98  # a margin: the overshoot is not exactly proportional
    else:
        raise SolverError(
            f"toppra's trajectory still exceeds the limits by {100 * (ratio - 1):.1f} % after tightening them",
            status="limits_exceeded", iterations=_MAX_TIGHTENINGS,
        )  # fmt: skip
    elapsed = time.perf_counter() - start
    duration = float(trajectory.duration)
    t = np.arange(0.0, duration, sample_dt)
    t = np.append(t, duration) if t[-1] < duration else t
    arrays = [np.asarray(trajectory(t, order), dtype=np.float64) for order in (0, 1, 2)]
    for array in (t, *arrays, waypoints):
        array.setflags(write=False)
    return RetimedPath(
        duration=duration, t=t, q=arrays[0], qdot=arrays[1], qddot=arrays[2], waypoints=waypoints, compute_seconds=elapsed,
        limit_scale=scale,
    )


def retime_run(report: Any, limits: JointLimits | None = None, *, sample_dt: float = 0.01) -> RetimedPath:
    """toppra's trajectory of a playback's joint path (a :class:`robots.playback.PlaybackReport`), push by push.

    A push is an external displacement, not a commanded motion: the path is retimed before and
    after each push (``report.push_ticks``) and the pieces follow one another in time, each from
    rest to rest; ``q`` jumps where the push moved the arm. A piece that barely moves (less than
    1 mrad) is kept as one sample at rest.

    Args:
        report: the playback.
        limits: default the report's.
        sample_dt: [s] step of the returned samples.

    Raises:
        SolverError: toppra found no parameterisation of a piece.
    """
    limits = report.limits if limits is None else limits
    bounds = [0, *(k for k in report.push_ticks if 0 < k < len(report.q)), len(report.q)]
    pieces, offset = [], 0.0
    for first, end in zip(bounds[:-1], bounds[1:], strict=True):
        path = np.asarray(report.q[first:end])
        try:
            piece = retime(path, limits, sample_dt=sample_dt)
        except ParameterError:  # a piece that does not move: it rests
            rest = np.zeros((1, path.shape[1]))
            piece = RetimedPath(duration=0.0, t=np.zeros(1), q=path[:1].copy(), qdot=rest, qddot=rest, waypoints=path[:1].copy(),
                                compute_seconds=0.0, limit_scale=1.0)  # fmt: skip
        pieces.append((offset, piece))
        offset += piece.duration
    if len(pieces) == 1:
        return pieces[0][1]

    def joined(name: str) -> np.ndarray:
        out = np.concatenate([getattr(piece, name) for _, piece in pieces])
        out.setflags(write=False)
        return out

    t = np.concatenate([start + piece.t for start, piece in pieces])
    t.setflags(write=False)
    return RetimedPath(
        duration=offset, t=t, q=joined("q"), qdot=joined("qdot"), qddot=joined("qddot"), waypoints=joined("waypoints"),
        compute_seconds=sum(piece.compute_seconds for _, piece in pieces), limit_scale=min(piece.limit_scale for _, piece in pieces),
    )  # fmt: skip
