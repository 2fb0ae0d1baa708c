"""The fields of the primitives as CasADi SX expressions, operation for operation as NumPy evaluates them.

Each function here builds, from a primitive's stored numbers, the same arithmetic its Python
evaluation runs, in the same order where the order matters for rounding, so that the generated
C code agrees with the Python field to about 1e-15 relative (the tests hold it to 1e-12):

- :func:`position_velocity`: ``f(x) = (sum_k h_k(z) (A_k z + b_k)) L / T``, ``z = (x - goal) / L``
  (:meth:`cdsp.primitives.position.PositionPrimitive.field_velocity`), with the responsibilities
  ``h_k`` of :meth:`cdsp.data.gaussian_mixture.GaussianMixture.responsibilities` (log-weights
  shifted by their maximum before the exponential; the division by their sum is taken once,
  after the sum over k, which changes the value by a few roundings only);
- :func:`generalised_squared_distance`: ``V = (x - goal)^T M(z) (x - goal)`` of a ``cdsp-sd``
  model, or ``(x - goal)^T M (x - goal)`` with its constant metric;
- :func:`angular_velocity`: ``omega = R(q*) J(e) f(e)``, ``e = 2 log(conj(q*) q)`` on the shortest
  arc (:meth:`cdsp.primitives.orientation.OrientationPrimitive.angular_velocity`, the branches of
  :mod:`cdsp.spaces.quaternion` for small angles included, as ``if_else``).

- :func:`warped_velocity`: ``f(x) = J_phi(z)^-1 f_latent(y)`` of a ``cdsp-warp`` model, ``y = goal +
  L (phi(z) - phi(0))`` (:meth:`cdsp.primitives.warped.WarpedPrimitive.velocity`): the warp and its
  Jacobian are the warp's own CasADi expressions (:meth:`cdsp.data.warp.GaussianWarp.casadi_functions`,
  what Python evaluates a few states with), the solve is Gaussian elimination with partial
  pivoting (LAPACK's ``gesv``, which NumPy calls); with :func:`latent_coordinates` and
  :func:`warped_squared_distance` (``V = |y - goal|_M^2``, the certified decreasing distance). The
  warp's inverse, a loop until converged, is hand-written C (:mod:`cdsp.export.warp_inverse`).

The goal is an input of every expression (an SX symbol), not a constant: the generated code
takes it at run time, and changing it translates (or turns) the field as ``with_goal`` does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from cdsp.data.gaussian_mixture import GaussianMixture
    from cdsp.primitives.orientation import OrientationPrimitive
    from cdsp.primitives.position import PositionPrimitive
    from cdsp.primitives.warped import WarpedPrimitive

#: Below these the quaternion logarithm and the SO(3) left Jacobian use their series
#: (the thresholds of :mod:`cdsp.spaces.quaternion`).
LOG_SMALL = 1e-8
JACOBIAN_SMALL = 1e-6
#: The mixture weights' exponents are clamped from below at this: ``exp`` of anything below about
#: -745.2 is 0.0 in double precision, so the clamp changes no value, but it keeps libm's ``exp`` off
#: its underflow path (errno and flag handling), which a state far from a component takes at every
#: call: a third of the pose twist's time in a batch, before the clamp.
EXP_FLOOR = -750.0


def _sum(terms: list[ca.SX]) -> ca.SX:
    """``((t0 + t1) + t2) + ...``: left to right, as NumPy sums a few terms."""
    total = terms[0]
    for term in terms[1:]:
        total = total + term
    return total


def _matrix_vector(matrix: np.ndarray, vector: list[ca.SX]) -> list[ca.SX]:
    """``matrix @ vector`` row by row; exact zeros of ``matrix`` drop out (they add 0.0 in NumPy)."""
    rows = []
    for row in np.asarray(matrix, dtype=np.float64):
        terms = [float(value) * vector[j] for j, value in enumerate(row) if value != 0.0]
        rows.append(_sum(terms) if terms else ca.SX(0.0))
    return rows


def mixture_weights(mixture: GaussianMixture, z: list[ca.SX]) -> tuple[list[ca.SX], ca.SX]:
    """The unnormalised weights ``exp(log w_k - max_j log w_j)`` and their sum: ``h_k = weight_k / sum``.

    As :meth:`GaussianMixture.responsibilities`: log-weights ``log pi_k - log|L_k| - |L_k^-1 (z - mu_k)|^2 / 2``
    (``L_k`` the Cholesky factor of ``Sigma_k``), shifted by their maximum before the exponential
    (clamped at :data:`EXP_FLOOR`, which changes no value).
    """
    chol = np.linalg.cholesky(mixture.covariances)
    inv_chol = np.linalg.inv(chol)  # what GaussianMixture caches, computed the same way
    log_norm = np.log(mixture.priors + 1e-300) - np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    log_weights = []
    for k in range(mixture.n_components):
        diff = [z[i] - float(mixture.means[k, i]) for i in range(len(z))]
        y = _matrix_vector(inv_chol[k], diff)
        log_weights.append(float(log_norm[k]) - 0.5 * _sum([y_i * y_i for y_i in y]))
    top = log_weights[0]
    for value in log_weights[1:]:
        top = ca.fmax(top, value)
    weights = [ca.exp(ca.fmax(value - top, EXP_FLOOR)) for value in log_weights]  # exp(x < -745.2) = 0.0 anyway
    return weights, _sum(weights)


def _column(values: list[ca.SX]) -> ca.SX:
    return ca.vertcat(*values)


def _entries(vector: ca.SX) -> list[ca.SX]:
    return [vector[i] for i in range(vector.shape[0])]


def scaled_state(field: PositionPrimitive, x: ca.SX, goal: ca.SX) -> list[ca.SX]:
    """``z = (x - goal) / L``, the field's goal-centred scaled coordinates."""
    length = float(field.length_scale)
    return [(x[i] - goal[i]) / length for i in range(field.dim)]


def position_velocity(field: PositionPrimitive, x: ca.SX, goal: ca.SX) -> ca.SX:
    """``f(x)`` translated to ``goal`` [data units / s], a (d, 1) expression (``field_velocity``)."""
    z = scaled_state(field, x, goal)
    weights, total = mixture_weights(field.mixture, z)
    d = field.dim
    zdot = []
    for i in range(d):
        linear = _sum([weights[k] * _sum([float(field.a[k, i, j]) * z[j] for j in range(d)]) for k in range(len(weights))])
        offset = [weights[k] * float(field.b[k, i]) for k in range(len(weights)) if field.b[k, i] != 0.0]
        # one division by the weights' sum per coordinate rather than one per weight (h_k = weight_k / sum):
        # the same value to a few roundings, 20 % less time for K = 8
        zdot.append((linear + _sum(offset) if offset else linear) / total)
    ratio = float(field.length_scale / field.time_scale)
    return _column([value * ratio for value in zdot])


def generalised_squared_distance(field: PositionPrimitive, x: ca.SX, goal: ca.SX) -> ca.SX:
    """``V = (x - goal)^T M (x - goal)`` [data units^2]: ``M(z)`` of a ``cdsp-sd`` model, else the constant M.

    For ``cdsp-sd`` this is ``L^2 z^T M(z) z`` as
    :meth:`cdsp.primitives.state_dependent.StateDependentPrimitive.generalised_squared_distance`;
    the certified region is ``{x in box : V <= level}``.
    """
    z = scaled_state(field, x, goal)
    metrics = getattr(field, "metrics", None)
    if metrics is None:
        weights, total, matrices = [ca.SX(1.0)], ca.SX(1.0), [np.asarray(field.metric, dtype=np.float64)]
    else:
        (weights, total), matrices = mixture_weights(field.metric_mixture, z), list(metrics)
    d = field.dim
    entries = [[_sum([weights[j] * float(matrices[j][r, c]) for j in range(len(weights))]) for c in range(d)] for r in range(d)]
    value = _sum([z[r] * _sum([entries[r][c] * z[c] for c in range(d)]) for r in range(d)]) / total
    return value * float(field.length_scale) ** 2


def quaternion_product(p: list[ca.SX], q: list[ca.SX]) -> list[ca.SX]:
    """Hamilton product ``p * q`` (w, x, y, z), as :func:`cdsp.spaces.quaternion.multiply`."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return [
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ]


def rotation_vector_at_goal(q: list[ca.SX], goal: list[ca.SX]) -> list[ca.SX]:
    """``e = 2 log(conj(q*) q)`` on the shortest arc [rad] (:meth:`UnitQuaternionSpace.to_tangent`)."""
    gw, gx, gy, gz = goal
    return rotation_vector(quaternion_product([gw, -gx, -gy, -gz], q))


def rotation_vector(r: list[ca.SX]) -> list[ca.SX]:
    """``2 log(r)`` of a unit quaternion ``r`` [w, x, y, z] on the shortest arc [rad]."""
    flip = r[0] < 0.0
    r = [ca.if_else(flip, -value, value) for value in r]
    w = ca.fmin(ca.fmax(r[0], -1.0), 1.0)
    u = r[1:]
    s = ca.sqrt(_sum([value * value for value in u]))
    angle = ca.atan2(s, w)
    small = s < LOG_SMALL
    scale = ca.if_else(small, 1.0 / ca.fmax(w, LOG_SMALL), angle / ca.if_else(small, 1.0, s))
    return [2.0 * (scale * value) for value in u]


def _cross(a: list[ca.SX], b: list[ca.SX]) -> list[ca.SX]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def left_jacobian_times(e: list[ca.SX], v: list[ca.SX]) -> list[ca.SX]:
    """``J(e) v = v + c1 (e x v) + c2 (e x (e x v))``, the SO(3) left Jacobian (:func:`quaternion.left_jacobian`)."""
    theta2 = _sum([value * value for value in e])
    theta = ca.sqrt(theta2)
    small = theta < JACOBIAN_SMALL
    safe = ca.if_else(small, 1.0, theta)
    c1 = ca.if_else(small, 0.5 - theta2 / 24.0, (1.0 - ca.cos(safe)) / (safe * safe))
    c2 = ca.if_else(small, 1.0 / 6.0 - theta2 / 120.0, (safe - ca.sin(safe)) / (safe * safe * safe))
    once = _cross(e, v)
    twice = _cross(e, once)
    return [v[i] + c1 * once[i] + c2 * twice[i] for i in range(3)]


def rotation_matrix(q: list[ca.SX]) -> list[list[ca.SX]]:
    """The rotation matrix of a unit quaternion (:func:`cdsp.spaces.quaternion.to_matrix`)."""
    w, x, y, z = q
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


def tangent_velocity(orientation: OrientationPrimitive, e: ca.SX) -> ca.SX:
    """``edot = f(e)`` [rad/s], the learned field on the tangent space at the goal (its equilibrium e = 0)."""
    return position_velocity(orientation.field, e, ca.SX.zeros(3, 1))


def angular_velocity(orientation: OrientationPrimitive, q: ca.SX, goal: ca.SX) -> ca.SX:
    """``omega = R(q*) J(e) f(e)`` [rad/s], world frame, at a unit quaternion ``q`` towards ``goal`` (both (4, 1))."""
    q_list, goal_list = _entries(q), _entries(goal)
    e = rotation_vector_at_goal(q_list, goal_list)
    edot = _entries(tangent_velocity(orientation, _column(e)))
    spatial = left_jacobian_times(e, edot)
    matrix = rotation_matrix(goal_list)
    return _column([_sum([matrix[i][j] * spatial[j] for j in range(3)]) for i in range(3)])


# --- cdsp-warp: a field certified in warped coordinates -----------------------------------------


def solve(matrix: list[list[ca.SX]], rhs: list[ca.SX]) -> list[ca.SX]:
    """``A x = b`` by Gaussian elimination with partial pivoting (the largest ``|pivot|``, the first on ties), as LAPACK's ``gesv``."""
    n = len(rhs)
    a = [list(row) + [rhs[i]] for i, row in enumerate(matrix)]
    for k in range(n):
        for p in range(k + 1, n):  # bring the largest |a[p][k]| (p >= k) to row k
            take = ca.fabs(a[p][k]) > ca.fabs(a[k][k])
            for j in range(k, n + 1):
                a[k][j], a[p][j] = ca.if_else(take, a[p][j], a[k][j]), ca.if_else(take, a[k][j], a[p][j])
        for i in range(k + 1, n):
            ratio = a[i][k] / a[k][k]
            for j in range(k + 1, n + 1):
                a[i][j] = a[i][j] - ratio * a[k][j]
    x: list[ca.SX] = [ca.SX(0.0)] * n
    for i in reversed(range(n)):
        terms = [a[i][j] * x[j] for j in range(i + 1, n)]
        x[i] = (a[i][n] - _sum(terms) if terms else a[i][n]) / a[i][i]
    return x


def _warp_origin(field: WarpedPrimitive) -> np.ndarray:
    """``phi(0)``, the number the Python chart holds (:class:`cdsp.spaces.warped.WarpedSpace`)."""
    return np.asarray(field._chart.origin, dtype=np.float64)


def latent_coordinates(field: WarpedPrimitive, x: ca.SX, goal: ca.SX) -> tuple[list[ca.SX], list[list[ca.SX]]]:
    """``y = goal + L (phi(z) - phi(0))``, ``z = (x - goal) / L``, and ``J_phi(z)`` (d x d): :meth:`WarpedSpace.jacobian`."""
    d, length = field.dim, float(field.length_scale)
    z = ca.vertcat(*[(x[i] - goal[i]) / length for i in range(d)])
    forward, _ = field.warp.casadi_functions()
    y, flat = forward(z)
    origin = _warp_origin(field)
    latent = [goal[i] + length * (y[i] - float(origin[i])) for i in range(d)]
    jacobian = [[flat[i + d * j] for j in range(d)] for i in range(d)]  # column-stacked
    return latent, jacobian


def warped_velocity(field: WarpedPrimitive, x: ca.SX, goal: ca.SX) -> ca.SX:
    """``f(x) = J_phi(z)^-1 f_latent(y)`` translated to ``goal`` [data units / s], a (d, 1) expression."""
    y, jacobian = latent_coordinates(field, x, goal)
    f = position_velocity(field.latent, _column(y), goal)
    return _column(solve(jacobian, _entries(f)))


def warped_squared_distance(field: WarpedPrimitive, x: ca.SX, goal: ca.SX) -> ca.SX:
    """``V = (y - goal)^T M (y - goal)`` [data units^2], M the latent metric: decays like ``exp(-rate t)`` along the field."""
    y, _ = latent_coordinates(field, x, goal)
    e = [y[i] - goal[i] for i in range(field.dim)]
    metric = np.asarray(field.metric, dtype=np.float64)
    return _sum([e[r] * _sum([float(metric[r, c]) * e[c] for c in range(field.dim)]) for r in range(field.dim)])


def field_velocity(field: Any, x: ca.SX, goal: ca.SX) -> ca.SX:
    """The velocity of a position field of any exported kind (plain, cdsp-sd or cdsp-warp) translated to ``goal``."""
    from cdsp.primitives.warped import WarpedPrimitive

    return warped_velocity(field, x, goal) if isinstance(field, WarpedPrimitive) else position_velocity(field, x, goal)
