"""Unit quaternions, scalar first: ``q = (w, x, y, z)``, shape ``(..., 4)``, everywhere in cdsp.

All functions broadcast over leading axes. ``q`` and ``-q`` are the same rotation: distances
and logarithms take the shortest arc. Angular velocities are expressed in the world frame,
``qdot = 0.5 * (0, omega) * q``, the convention of Pinocchio's ``LOCAL_WORLD_ALIGNED``
Jacobians. Pinocchio (and scipy) store ``(x, y, z, w)``: convert only with
:func:`from_xyzw` / :func:`to_xyzw`.

Written here rather than taken from scipy's ``Rotation`` because the learning code needs the
quaternion logarithm and exponential themselves (the tangent space at the goal), batched on
plain arrays, with the sign kept under control; the tests check every conversion against
scipy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdsp.exceptions import QuaternionError

#: Default tolerance on ``| |q| - 1 |`` for input quaternions.
UNIT_TOL = 1e-6

#: Below this angle the series expansions of exp and log are used (no 0/0).
_SMALL = 1e-8

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _array(q: Any, last: int, name: str) -> np.ndarray:
    try:
        out = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise QuaternionError(f"{name} must be numeric: {exc}") from None
    if out.ndim == 0 or out.shape[-1] != last:
        raise QuaternionError(f"{name} must have shape (..., {last}), got {out.shape}")
    return out


def multiply(p: Any, q: Any) -> np.ndarray:
    """Hamilton product ``p * q`` (apply ``q`` first, then ``p``)."""
    p = _array(p, 4, "p")
    q = _array(q, 4, "q")
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def conjugate(q: Any) -> np.ndarray:
    """``(w, -x, -y, -z)``: the inverse of a unit quaternion."""
    q = _array(q, 4, "q")
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def exp(v: Any) -> np.ndarray:
    """Quaternion exponential of a pure quaternion ``(0, v)``: ``(cos|v|, sin|v| v/|v|)``.

    Args:
        v: shape (..., 3).

    Returns:
        Unit quaternions, shape (..., 4). ``exp(v)`` rotates by the angle ``2 |v|``.
    """
    v = _array(v, 3, "v")
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    small = angle < _SMALL
    safe = np.where(small, 1.0, angle)
    # sin(a)/a -> 1 - a^2/6 near zero.
    scale = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    return np.concatenate([np.cos(angle), scale * v], axis=-1)


def log(q: Any) -> np.ndarray:
    """Logarithm of a unit quaternion on the shortest arc: ``v`` with ``exp(v) = +-q``, ``|v| <= pi/2``.

    ``q`` and ``-q`` give the same result (the rotation angle is ``2 |v| <= pi``).

    Args:
        q: unit quaternions, shape (..., 4).

    Returns:
        shape (..., 3).
    """
    q = _array(q, 4, "q")
    q = np.where(q[..., :1] < 0.0, -q, q)
    w = np.clip(q[..., :1], -1.0, 1.0)
    u = q[..., 1:]
    s = np.linalg.norm(u, axis=-1, keepdims=True)
    angle = np.arctan2(s, w)
    small = s < _SMALL
    safe = np.where(small, 1.0, s)
    # angle / s -> 1 / w near zero (w ~ 1 there).
    scale = np.where(small, 1.0 / np.maximum(w, _SMALL), angle / safe)
    return scale * u


def to_rotation_vector(q: Any) -> np.ndarray:
    """Rotation vector (axis times angle, angle in [0, pi]) of unit quaternions: ``2 log(q)``."""
    return 2.0 * log(q)


def from_rotation_vector(r: Any) -> np.ndarray:
    """Unit quaternion of a rotation vector: ``exp(r / 2)``."""
    return exp(0.5 * _array(r, 3, "rotation vector"))


def to_matrix(q: Any) -> np.ndarray:
    """Rotation matrices, shape (..., 3, 3), of unit quaternions."""
    q = _array(q, 4, "q")
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_matrix(matrix: Any) -> np.ndarray:
    """Unit quaternions (w >= 0) of rotation matrices, shape (..., 3, 3).

    Shepperd's method: the largest of the four squared components is computed from the
    diagonal first, so no branch divides by a small number.
    """
    r = np.asarray(matrix, dtype=np.float64)
    if r.ndim < 2 or r.shape[-2:] != (3, 3):
        raise QuaternionError(f"rotation matrices must have shape (..., 3, 3), got {r.shape}")
    trace = np.trace(r, axis1=-2, axis2=-1)
    diag = np.diagonal(r, axis1=-2, axis2=-1)
    candidates = np.concatenate([trace[..., None], diag], axis=-1)
    best = np.argmax(candidates, axis=-1)
    out = np.empty(r.shape[:-2] + (4,))
    r21_12 = r[..., 2, 1] - r[..., 1, 2]
    r02_20 = r[..., 0, 2] - r[..., 2, 0]
    r10_01 = r[..., 1, 0] - r[..., 0, 1]
    r01_10 = r[..., 0, 1] + r[..., 1, 0]
    r02p20 = r[..., 0, 2] + r[..., 2, 0]
    r12_21 = r[..., 1, 2] + r[..., 2, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        s0 = np.sqrt(np.maximum(1.0 + trace, 0.0)) * 2.0
        q0 = np.stack([0.25 * s0, r21_12 / s0, r02_20 / s0, r10_01 / s0], -1)
        s1 = np.sqrt(np.maximum(1.0 + 2 * diag[..., 0] - trace, 0.0)) * 2.0
        q1 = np.stack([r21_12 / s1, 0.25 * s1, r01_10 / s1, r02p20 / s1], -1)
        s2 = np.sqrt(np.maximum(1.0 + 2 * diag[..., 1] - trace, 0.0)) * 2.0
        q2 = np.stack([r02_20 / s2, r01_10 / s2, 0.25 * s2, r12_21 / s2], -1)
        s3 = np.sqrt(np.maximum(1.0 + 2 * diag[..., 2] - trace, 0.0)) * 2.0
        q3 = np.stack([r10_01 / s3, r02p20 / s3, r12_21 / s3, 0.25 * s3], -1)
    for index, candidate in enumerate((q0, q1, q2, q3)):
        mask = best == index
        out[mask] = candidate[mask]
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return np.where(out[..., :1] < 0.0, -out, out)


def distance(q1: Any, q2: Any) -> np.ndarray | float:
    """Rotation angle between unit quaternions, shortest arc: ``2 arccos |<q1, q2>|`` [rad].

    Computed as ``2 |log(q1 * conj(q2))|`` (same value, accurate for small angles).
    """
    d = 2.0 * np.linalg.norm(log(multiply(q1, conjugate(q2))), axis=-1)
    return float(d) if np.ndim(d) == 0 else d


def make_continuous(q: Any) -> np.ndarray:
    """Flip signs along a sequence so that consecutive quaternions have ``<q_i, q_i+1> >= 0``.

    Demonstrations must be sign-continuous before learning: a recorder may return ``-q``
    for the same rotation at any sample.

    Args:
        q: shape (n, 4), or (n, ..., 4) for several sequences side by side (along axis 0).
    """
    q = _array(q, 4, "quaternions")
    if q.ndim < 2:
        raise QuaternionError(f"expected a sequence of shape (n, 4), got {q.shape}")
    if len(q) < 2:
        return q.copy()
    flips = np.sum(q[1:] * q[:-1], axis=-1) < 0.0
    signs = np.where(np.cumsum(flips, axis=0) % 2 == 1, -1.0, 1.0)
    signs = np.concatenate([np.ones((1,) + signs.shape[1:]), signs])
    return q * signs[..., None]


def check_unit(q: Any, name: str = "quaternion", *, tol: float = UNIT_TOL, normalize: bool = False) -> np.ndarray:
    """Validate unit quaternions and return a float64 copy.

    Args:
        q: shape (..., 4), scalar first.
        name: what the array is, for the error message.
        tol: accepted ``| |q| - 1 |``.
        normalize: divide by the norm instead of refusing non-unit input (an explicit opt-in:
            a norm far from 1 usually means a wrong column order or units).

    Raises:
        QuaternionError: wrong shape, NaN/inf, a zero quaternion, or (without ``normalize``)
            a norm further than ``tol`` from 1; the message names the first bad row.
    """
    q = np.array(_array(q, 4, name), dtype=np.float64)
    flat = q.reshape(-1, 4)
    bad = np.flatnonzero(~np.all(np.isfinite(flat), axis=1))
    if bad.size:
        raise QuaternionError(f"{name} contains NaN or inf at row {int(bad[0])}")
    norms = np.linalg.norm(flat, axis=1)
    zero = np.flatnonzero(norms < 1e-12)
    if zero.size:
        raise QuaternionError(f"{name} is zero at row {int(zero[0])}")
    if normalize:
        return q / np.linalg.norm(q, axis=-1, keepdims=True)
    off = np.flatnonzero(np.abs(norms - 1.0) > tol)
    if off.size:
        i = int(off[0])
        raise QuaternionError(
            f"{name} is not unit at row {i}: norm {norms[i]:.6g} (tolerance {tol:g}); "
            "check the column order (cdsp expects w, x, y, z) or pass normalize=True"
        )
    return q


def from_xyzw(q: Any) -> np.ndarray:
    """Scalar-last ``(x, y, z, w)`` (Pinocchio, scipy, ROS) to cdsp's ``(w, x, y, z)``."""
    q = _array(q, 4, "q")
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def to_xyzw(q: Any) -> np.ndarray:
    """cdsp's ``(w, x, y, z)`` to scalar-last ``(x, y, z, w)`` (Pinocchio, scipy, ROS)."""
    q = _array(q, 4, "q")
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def angular_velocity(q0: Any, q1: Any, dt: float) -> np.ndarray:
    """World-frame angular velocity that turns ``q0`` into ``q1`` in ``dt`` seconds.

    ``omega = 2 log(q1 * conj(q0)) / dt`` [rad/s], shortest arc.
    """
    if not dt > 0:
        raise QuaternionError(f"dt must be positive, got {dt}")
    return 2.0 * log(multiply(q1, conjugate(q0))) / dt


def integrate(q: Any, omega: Any, dt: float) -> np.ndarray:
    """Rotate ``q`` by the world-frame angular velocity ``omega`` for ``dt``: ``exp(omega dt / 2) * q``.

    The result is unit to machine precision (the exponential map, not an Euler step on q).
    """
    step = exp(0.5 * dt * _array(omega, 3, "omega"))
    out = multiply(step, q)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def mean_quaternion(q: Any) -> np.ndarray:
    """Average orientation of unit quaternions (n, 4): the principal eigenvector of ``sum q q^T``.

    Sign-invariant (Markley et al. 2007); returned with ``w >= 0``.
    """
    q = check_unit(q, "quaternions")
    _, vectors = np.linalg.eigh(q.T @ q)
    mean = vectors[:, -1]
    return mean if mean[0] >= 0 else -mean


def left_jacobian(e: np.ndarray) -> np.ndarray:
    """SO(3) left Jacobian ``J(e)``, shape (..., 3, 3): ``d/dt Exp(e) Exp(e)^T = [J(e) edot]x``."""
    e = np.asarray(e, dtype=np.float64)
    theta = np.linalg.norm(e, axis=-1)[..., None, None]
    skew = np.zeros(e.shape[:-1] + (3, 3))
    skew[..., 0, 1], skew[..., 0, 2], skew[..., 1, 2] = -e[..., 2], e[..., 1], -e[..., 0]
    skew[..., 1, 0], skew[..., 2, 0], skew[..., 2, 1] = e[..., 2], -e[..., 1], e[..., 0]
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    # Series near 0: (1 - cos)/t^2 -> 1/2 - t^2/24, (t - sin)/t^3 -> 1/6 - t^2/120.
    c1 = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c2 = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) + c1 * skew + c2 * (skew @ skew)
