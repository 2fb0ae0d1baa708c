"""The whole control tick in one C call: the arm's kinematics, the learned field and the IK's QP, compiled.

The Python tick (:mod:`robots.playback`) makes three calls at each tick: Pinocchio's
kinematics (``Arm.pose_and_jacobian``), the field's twist and the IK step
(:class:`robots.ik.DifferentialIK`), 40 to 140 us with the compiled field of
:mod:`cdsp.export` (by the machine's load), most of it NumPy's per-call overhead on 6 x 7
matrices. Here the same arithmetic is C, generated for one arm, one IK and one field
(:func:`compile_tick`), and an untimed tick is one ctypes call (:meth:`CompiledTick.control`,
about 5 us):

1. **kinematics**: the arm's serial chain, written by CasADi from the Pinocchio model's joint
   placements (revolute joints about x, y or z, what Baxter, the Panda and the UR5 have): the
   gripper position, its quaternion (Eigen's conversion of the rotation matrix, as
   ``Arm.pose_and_jacobian`` calls it, then ``w >= 0``) and the ``LOCAL_WORLD_ALIGNED``
   Jacobian, column ``j`` being ``(a_j x (p - p_j), a_j)``; equal to Pinocchio's to ~1e-15;
2. **the field**: the untimed twist, the expressions of :mod:`cdsp.export.symbolic` (a pose
   model's, or the draw demo's held pen over a 2-D model on a plane, :mod:`robots.fields`);
3. **the IK's QP**, :meth:`DifferentialIK.build`'s problem: the Jacobian's singular values and
   its row space by one-sided (Hestenes) Jacobi rotations of its six rows, repeated until no
   pair of rows is further than 1e-15 from orthogonal (what the SVD gives, to rounding: the
   smallest singular value for the damping, the rank for the null-space projector), then
   ``P`` and ``c``, the bounds, and the unconstrained minimiser by a Cholesky solve. That is
   the IK's formulation unchanged, so the compiled tick and the Python tick take the same joint
   paths to rounding (tests/robots/test_compiled_tick.py: 1e-9 rad over whole playbacks).

Step 3 is written in C by hand (:func:`_ik_c_code`; loops until convergence) around CasADi's
code of steps 1 and 2: unrolled as an expression, the Jacobi sweeps alone would be some 15 000
operations, ten seconds of compilation. When the unconstrained minimiser leaves the box of
the bounds, Python solves the QP the C code built with DAQP (:meth:`DifferentialIK.solve`),
exactly as the Python tick does: the C code never decides an active set on its own.

A timed tick (``play``'s default: the primitive's rollout step with its time law, in Python)
calls steps 1 and 3 in C around it (:meth:`CompiledTick.timed_control`), the step's field
evaluations calling the same library (:func:`cdsp.export.compiled_primitive`).

The tick is a function of the export of the field (``NAME_tick``, and ``NAME_kinematics`` and
``NAME_tick_ik`` for a timed tick, in the library of :func:`cdsp.export.export_c`, documented
in its header), so it is plain C too: the folder builds without Python, for a controller of
that arm.
"""

from __future__ import annotations

import abc
import ctypes
from typing import Any

import casadi as ca
import numpy as np

from cdsp.exceptions import ExportError, ParameterError
from cdsp.export import CompiledLibrary, compile_primitive, position_field, symbolic
from cdsp.export.description import number, numbers
from cdsp.export.entry_points import Argument, CCode, EntryPoint
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.primitives.pose import PosePrimitive
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.state_dependent import StateDependentPrimitive
from cdsp.primitives.warped import WarpedPrimitive
from robots.arm import Arm
from robots.fields import HeldOrientation, PlanarField, certified_region_mask
from robots.ik import DifferentialIK, IkProblem, IkStep

#: The axis of each revolute joint model the kinematics knows (Pinocchio's short names).
JOINT_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}

#: Two rows of the Jacobian count as orthogonal when their cosine is below this (the Jacobi rotations stop).
ORTHOGONAL = 1e-15
#: At most this many Jacobi sweeps (5 to 7 reach ORTHOGONAL on the arms here; a few rank-deficient postures 10).
MAX_SWEEPS = 40
#: at_bound's tolerance, :meth:`DifferentialIK.step`'s.
BOUND_TOL = 1e-9


# --- the symbolic kinematics -----------------------------------------------------------------


def _sum(terms: list[Any]) -> Any:
    total = terms[0]
    for term in terms[1:]:
        total = total + term
    return total


def _compose(rotation: list[list[Any]], translation: list[Any], placement: Any) -> tuple[list[list[Any]], list[Any]]:
    """``(R, t) * placement`` with a constant Pinocchio SE3."""
    local_r = np.asarray(placement.rotation, dtype=np.float64)
    local_t = np.asarray(placement.translation, dtype=np.float64)
    r = [[_sum([rotation[i][k] * float(local_r[k, j]) for k in range(3) if local_r[k, j] != 0.0] or [ca.SX(0.0)])
          for j in range(3)] for i in range(3)]  # fmt: skip
    t = [translation[i] + _sum([rotation[i][k] * float(local_t[k]) for k in range(3) if local_t[k] != 0.0] or [ca.SX(0.0)])
         for i in range(3)]  # fmt: skip
    return r, t


def check_arm(arm: Arm) -> None:
    """Raise unless the compiled kinematics can express ``arm``: a chain of revolute joints about x, y or z.

    Raises:
        ParameterError: another joint model (the message names it), or fewer than 6 joints.
    """
    model = arm.model
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in JOINT_AXES:
            raise ParameterError(f"the compiled tick writes the kinematics of revolute joints about x, y or z; "
                                 f"{arm.title}'s joint {model.names[j]} is a {kind}")  # fmt: skip
    if arm.n_joints < 6:
        raise ParameterError(f"the compiled tick needs an arm of at least 6 joints (a 6 x n Jacobian of rank 6), "
                             f"{arm.title} has {arm.n_joints}")  # fmt: skip


def kinematics(arm: Arm, q: ca.SX) -> tuple[list[Any], list[list[Any]], list[list[Any]]]:
    """The controlled frame's position (3), rotation (3 x 3) and ``LOCAL_WORLD_ALIGNED`` Jacobian (6 x n) at ``q``.

    As Pinocchio computes them (``oMi = oMparent * placement * R_axis(q_i)``, the frame's
    placement on its joint), in CasADi expressions.
    """
    check_arm(arm)
    model = arm.model
    identity = [[ca.SX(1.0 if i == j else 0.0) for j in range(3)] for i in range(3)]
    rotations: list[Any] = [identity] + [None] * (model.njoints - 1)
    translations: list[Any] = [[ca.SX(0.0)] * 3] + [None] * (model.njoints - 1)
    axes: list[Any] = [None] * model.njoints
    for j in range(1, model.njoints):
        joint = model.joints[j]
        parent = model.parents[j]
        before, t = _compose(rotations[parent], translations[parent], model.jointPlacements[j])
        a = JOINT_AXES[joint.shortname()]
        b, d = (a + 1) % 3, (a + 2) % 3
        c, s = ca.cos(q[joint.idx_q]), ca.sin(q[joint.idx_q])
        after = [row[:] for row in before]
        for i in range(3):  # R * R_a(q): the two columns across the axis turn
            after[i][b] = before[i][b] * c + before[i][d] * s
            after[i][d] = before[i][d] * c - before[i][b] * s
        rotations[j], translations[j] = after, t
        axes[j] = [before[i][a] for i in range(3)]
    frame = model.frames[model.getFrameId(arm.frame_name)]
    rotation, position = _compose(rotations[frame.parentJoint], translations[frame.parentJoint], frame.placement)
    jacobian = [[ca.SX(0.0)] * model.nv for _ in range(6)]
    j = frame.parentJoint
    while j > 0:
        w, p = axes[j], translations[j]
        r = [position[i] - p[i] for i in range(3)]
        linear = [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]]
        column = model.joints[j].idx_v
        for i in range(3):
            jacobian[i][column] = linear[i]
            jacobian[3 + i][column] = w[i]
        j = model.parents[j]
    return position, rotation, jacobian


def quaternion_of_rotation(m: list[list[Any]]) -> list[Any]:
    """``(w, x, y, z)``, ``w >= 0``, of a rotation matrix: Eigen's conversion (``robots.arm.quaternion_from_rotation``).

    The trace branch when the trace is positive, else the branch of the largest diagonal
    entry, as Eigen's ``quaternionbase_assign_impl``; then the sign that makes ``w >= 0``.
    """
    trace = m[0][0] + m[1][1] + m[2][2]
    root = ca.sqrt(ca.fmax(trace, 0.0) + 1.0)
    half = 0.5 / root
    positive = [0.5 * root, (m[2][1] - m[1][2]) * half, (m[0][2] - m[2][0]) * half, (m[1][0] - m[0][1]) * half]
    branches = []
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        root_i = ca.sqrt(ca.fmax(m[i][i] - m[j][j] - m[k][k] + 1.0, 0.0))
        half_i = 0.5 / ca.if_else(root_i > 0.0, root_i, 1.0)
        xyz: list[Any] = [None] * 3
        xyz[i] = 0.5 * root_i
        xyz[j] = (m[j][i] + m[i][j]) * half_i
        xyz[k] = (m[k][i] + m[i][k]) * half_i
        branches.append([(m[k][j] - m[j][k]) * half_i, *xyz])
    second = m[1][1] > m[0][0]
    third = m[2][2] > ca.if_else(second, m[1][1], m[0][0])
    negative = [ca.if_else(third, branches[2][c], ca.if_else(second, branches[1][c], branches[0][c])) for c in range(4)]
    q = [ca.if_else(trace > 0.0, positive[c], negative[c]) for c in range(4)]
    flip = q[0] < 0.0
    return [ca.if_else(flip, -value, value) for value in q]


# --- the fields the tick can compile -------------------------------------------------------------


class _TickField(abc.ABC):
    """A field's twist as an expression, and the run-time parameters it takes from a Python field of its kind."""

    #: the export's model (the learned primitive) and the parameters' names and sizes
    model: Any
    parameters: tuple[tuple[str, int, str], ...]

    @abc.abstractmethod
    def twist(self, position: list[Any], quaternion: list[Any], values: dict[str, ca.SX]) -> list[Any]:
        """The twist ``[v; omega]`` at the pose, as expressions of the run-time parameters ``values``."""

    @abc.abstractmethod
    def values(self, field: Any) -> dict[str, np.ndarray]:
        """The run-time parameters' values for a Python field of this kind."""


def _exportable_position(field: Any, warped: bool = False) -> bool:
    return type(field) in ((PositionPrimitive, StateDependentPrimitive) + ((WarpedPrimitive,) if warped else ()))


class _PoseTick(_TickField):
    """A pose model: ``(v, omega)`` of its two parts, the goal pose as run-time parameters."""

    parameters = (("goal_x", 3, "the goal position [m]"), ("goal_q", 4, "the goal orientation, a unit quaternion (w, x, y, z)"))

    def __init__(self, pose: PosePrimitive) -> None:
        self.model = pose

    def twist(self, position: list[Any], quaternion: list[Any], values: dict[str, ca.SX]) -> list[Any]:
        v = symbolic.position_velocity(self.model.position, ca.vertcat(*position), values["goal_x"])
        omega = symbolic.angular_velocity(self.model.orientation, ca.vertcat(*quaternion), values["goal_q"])
        return [v[i] for i in range(3)] + [omega[i] for i in range(3)]

    def values(self, field: Any) -> dict[str, np.ndarray]:
        return {"goal_x": np.asarray(field.goal_position, dtype=np.float64),
                "goal_q": np.asarray(field.goal_quaternion, dtype=np.float64)}  # fmt: skip


def _rotation_vector_of_product(q: list[Any], held: list[Any]) -> list[Any]:
    """``2 log(q * conj(held))`` on the shortest arc, as :func:`cdsp.spaces.quaternion.to_rotation_vector`."""
    return symbolic.rotation_vector(symbolic.quaternion_product(q, [held[0], -held[1], -held[2], -held[3]]))


class _HeldTick(_TickField):
    """:class:`robots.fields.HeldOrientation` over a :class:`PlanarField` of a 2-D model or a 3-D model in metres
    (cdsp, seds, cdsp-sd or cdsp-warp).

    Parameters: the held quaternion, and for a plane its origin and the 2-D model's goal (what
    ``with_goal`` moves), for a 3-D model its goal: the numbers the Python field holds, so the
    tick computes what its ``twist`` computes.
    """

    def __init__(self, field: HeldOrientation) -> None:
        self._gain = field.gain
        inner = field.position_field
        self._plane = inner if isinstance(inner, PlanarField) else None
        learned = self._plane.primitive if self._plane is not None else inner
        learned = getattr(getattr(learned, "library", None), "primitive", learned)  # a compiled field: its model
        if not _exportable_position(learned, warped=True) or (self._plane is None) != (learned.dim == 3):
            raise ParameterError(f"the compiled tick plays a held orientation over a 2-D position model on a plane or "
                                 f"a 3-D one, got {type(inner).__name__} of {type(learned).__name__}")  # fmt: skip
        self.model = learned
        if self._plane is not None:
            self.parameters = (("origin", 3, "the plane's origin [m] (a goal change moves it along the normal)"),
                               ("plane_goal", 2, "the 2-D model's goal [its data units]"),
                               ("held_q", 4, "the held orientation, a unit quaternion (w, x, y, z)"))  # fmt: skip
        else:
            self.parameters = (("goal_x", 3, "the goal position [m]"),
                               ("held_q", 4, "the held orientation, a unit quaternion (w, x, y, z)"))  # fmt: skip

    def twist(self, position: list[Any], quaternion: list[Any], values: dict[str, ca.SX]) -> list[Any]:
        held = [values["held_q"][i] for i in range(4)]
        error = _rotation_vector_of_product(quaternion, held)
        omega = [-self._gain * value for value in error]
        if self._plane is None:
            v = symbolic.field_velocity(self.model, ca.vertcat(*position), values["goal_x"])
            return [v[i] for i in range(3)] + omega
        plane = self._plane
        axes, normal, scale, gain = plane.axes, np.cross(plane.axes[:, 0], plane.axes[:, 1]), plane.scale, plane._normal_gain
        offset = [position[i] - values["origin"][i] for i in range(3)]
        u = [_sum([offset[i] * float(axes[i, k]) for i in range(3)]) / scale for k in range(2)]
        f = symbolic.field_velocity(self.model, ca.vertcat(*u), values["plane_goal"])
        along = _sum([float(normal[i]) * offset[i] for i in range(3)])
        v = [_sum([float(scale * axes[i, k]) * f[k] for k in range(2)]) - float(gain * normal[i]) * along for i in range(3)]
        return v + omega

    def values(self, field: Any) -> dict[str, np.ndarray]:
        held = {"held_q": np.asarray(field.goal_quaternion, dtype=np.float64)}
        inner = field.position_field
        if self._plane is None:
            return {"goal_x": np.asarray(inner.goal, dtype=np.float64), **held}
        return {"origin": inner.origin, "plane_goal": np.asarray(inner.primitive.goal, dtype=np.float64), **held}


def _tick_field(field: Any) -> _TickField:
    """What the tick computes for ``field``.

    Raises:
        ParameterError: a field whose twist the tick does not compile (the message says which it does).
    """
    if isinstance(field, PosePrimitive):
        if not (_exportable_position(field.position) and type(field.orientation) is OrientationPrimitive
                and type(field.orientation.field) is PositionPrimitive):  # fmt: skip
            raise ParameterError(f"the compiled tick compiles the fields of cdsp, seds and cdsp-sd pose models, not "
                                 f"of a {field.position.kind!r} position part")  # fmt: skip
        return _PoseTick(field)
    if isinstance(field, HeldOrientation):
        return _HeldTick(field)
    raise ParameterError(f"the compiled tick compiles a pose model (cdsp.fit_pose) or a held orientation over a "
                         f"position model (robots.fields.HeldOrientation), got a {type(field).__name__}")  # fmt: skip


# --- the IK, in C ----------------------------------------------------------------------------


def _c_array(values: Any) -> str:
    return numbers(np.asarray(values, dtype=np.float64).ravel())


#: The outputs of NAME_tick: (name, size as a function of n, documentation).
def _outputs(n: int) -> list[Argument]:
    return [
        Argument("position", 3, True, "the gripper position [m], world (base) frame"),
        Argument("quaternion", 4, True, "the gripper orientation, unit (w, x, y, z), w >= 0"),
        Argument("jacobian", 6 * n, True, f"row-major 6 x {n} LOCAL_WORLD_ALIGNED Jacobian, rows (v; omega)", (6, n)),
        Argument("twist", 6, True, "the field's twist (v [m/s]; omega [rad/s]), world frame"),
        Argument("P", n * n, True, f"row-major {n} x {n}: the QP's Hessian", (n, n)),
        Argument("c", n, True, "the QP's linear term"),
        Argument("lower", n, True, "the joint-velocity lower bounds [rad/s]"),
        Argument("upper", n, True, "the joint-velocity upper bounds [rad/s]"),
        Argument("qdot", n, True, "the unconstrained minimiser -P^-1 c [rad/s]: the step when inside = 1"),
        Argument("achieved", 6, True, "J qdot: the twist those joint velocities produce"),
        Argument("at_bound", n, True, "1.0 for a joint whose qdot is within 1e-9 of a bound, else 0.0"),
        Argument("inside", 1, True, "1.0 when qdot is within the bounds (the QP's solution), else 0.0 (solve the QP)"),
        Argument("sigma_min", 1, True, "the Jacobian's smallest singular value"),
        Argument("damping", 1, True, "the damping lambda used [m]"),
    ]


_IK_C = r"""
/* @NAME@_cs_tick: one control tick of @TITLE@ (written by robots.compiled_tick, not by CasADi).
 * CasADi's @NAME@_cs_tick_kinematics gives the pose, the Jacobian and the field's twist at q; then
 * robots.ik.DifferentialIK.build's QP (the singular values and the row space of J by one-sided Jacobi
 * rotations of its rows), its unconstrained minimiser (Cholesky) and whether it lies within the bounds. */
static const double @NAME@_tick_posture[@N@] = @POSTURE@;
static const double @NAME@_tick_q_lower[@N@] = @LOWER@;
static const double @NAME@_tick_q_upper[@N@] = @UPPER@;
static const double @NAME@_tick_v_max[@N@] = @VMAX@;
static const double @NAME@_tick_weights[6] = @WEIGHTS@;

/* The IK step at q (n), J (6 x n, row-major) and twist (6): res[0..9] = P, c, lower, upper, qdot, achieved,
 * at_bound, inside, sigma_min, damping (a null pointer: not wanted). */
static int @NAME@_tick_ik(const double *q, const double *J, const double *twist, casadi_real **res) {
  enum { n = @N@ };
  double R[6][n], sigma[6], N_[n][n], P[n][n], c[n], lower[n], upper[n];
  double L[n][n], y[n], x[n], achieved[6], at_bound[n], post[n];
  double smin, smax, tol, d2, ratio, g = @LIMIT_GAIN_OVER_DT@, inside = 1.0;
  int i, j, k, l, sweep, rotated;
  /* One-sided Jacobi: rotate pairs of rows of J until they are orthogonal; then row i is sigma_i v_i^T. */
  for (i = 0; i < 6; ++i) for (j = 0; j < n; ++j) R[i][j] = J[i * n + j];
  for (sweep = 0; sweep < @MAX_SWEEPS@; ++sweep) {
    rotated = 0;
    for (i = 0; i < 5; ++i) {
      for (k = i + 1; k < 6; ++k) {
        double alpha = 0.0, beta = 0.0, gamma = 0.0, zeta, t, cs, sn, a, b;
        for (j = 0; j < n; ++j) {
          alpha += R[i][j] * R[i][j];
          beta += R[k][j] * R[k][j];
          gamma += R[i][j] * R[k][j];
        }
        if (!(fabs(gamma) > @ORTHOGONAL@ * sqrt(alpha * beta))) continue;
        rotated = 1;
        zeta = (beta - alpha) / (2.0 * gamma);
        t = fabs(zeta) > 1e150 ? 0.5 / zeta : (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
        cs = 1.0 / sqrt(1.0 + t * t);
        sn = cs * t;
        for (j = 0; j < n; ++j) {
          a = R[i][j];
          b = R[k][j];
          R[i][j] = cs * a - sn * b;
          R[k][j] = sn * a + cs * b;
        }
      }
    }
    if (!rotated) break;
  }
  for (i = 0; i < 6; ++i) {
    double s = 0.0;
    for (j = 0; j < n; ++j) s += R[i][j] * R[i][j];
    sigma[i] = sqrt(s);
  }
  smin = sigma[0]; smax = sigma[0];
  for (i = 1; i < 6; ++i) {
    if (sigma[i] < smin) smin = sigma[i];
    if (sigma[i] > smax) smax = sigma[i];
  }
  d2 = @DAMPING2@;
  if (smin < @THRESHOLD@) {
    ratio = smin / @THRESHOLD@;
    d2 += @MAX_DAMPING2@ * (1.0 - ratio * ratio);
  }
  /* The null-space projector N = I - sum over the rank of v_i v_i^T (rank: sigma_i > 1e-9 max(1, sigma_max)). */
  tol = 1e-9 * (smax > 1.0 ? smax : 1.0);
  for (j = 0; j < n; ++j) for (l = 0; l < n; ++l) N_[j][l] = j == l ? 1.0 : 0.0;
  for (i = 0; i < 6; ++i) {
    if (!(sigma[i] > tol)) continue;
    for (j = 0; j < n; ++j) for (l = 0; l < n; ++l) N_[j][l] -= R[i][j] * R[i][l] / (sigma[i] * sigma[i]);
  }
  /* P = J^T W J + d2 I + rho N, c = -J^T W twist - rho N k (posture - q) */
  for (j = 0; j < n; ++j) post[j] = @POSTURE_GAIN@ * (@NAME@_tick_posture[j] - q[j]);
  for (j = 0; j < n; ++j) {
    double cj = 0.0, nj = 0.0;
    for (l = 0; l < n; ++l) {
      double s = 0.0;
      for (k = 0; k < 6; ++k) s += J[k * n + j] * @NAME@_tick_weights[k] * J[k * n + l];
      P[j][l] = s + (j == l ? d2 : 0.0) + @POSTURE_WEIGHT@ * N_[j][l];
      nj += N_[j][l] * post[l];
    }
    for (k = 0; k < 6; ++k) cj += J[k * n + j] * @NAME@_tick_weights[k] * twist[k];
    c[j] = -cj - @POSTURE_WEIGHT@ * nj;
  }
  /* The bounds: max(-v_max, g (q_min - q)) <= qdot <= min(v_max, g (q_max - q)), each side of 0. */
  for (j = 0; j < n; ++j) {
    double lo = g * (@NAME@_tick_q_lower[j] - q[j]), hi = g * (@NAME@_tick_q_upper[j] - q[j]);
    lo = -@NAME@_tick_v_max[j] > lo ? -@NAME@_tick_v_max[j] : lo;
    hi = @NAME@_tick_v_max[j] < hi ? @NAME@_tick_v_max[j] : hi;
    lower[j] = lo < 0.0 ? lo : 0.0;
    upper[j] = hi > 0.0 ? hi : 0.0;
  }
  /* P x = -c by Cholesky (P is symmetric positive definite: d2 > 0). */
  for (j = 0; j < n; ++j) {
    double s = P[j][j];
    for (k = 0; k < j; ++k) s -= L[j][k] * L[j][k];
    if (!(s > 0.0)) return 1;
    L[j][j] = sqrt(s);
    for (i = j + 1; i < n; ++i) {
      double t = P[i][j];
      for (k = 0; k < j; ++k) t -= L[i][k] * L[j][k];
      L[i][j] = t / L[j][j];
    }
  }
  for (i = 0; i < n; ++i) {
    double s = -c[i];
    for (k = 0; k < i; ++k) s -= L[i][k] * y[k];
    y[i] = s / L[i][i];
  }
  for (i = n - 1; i >= 0; --i) {
    double s = y[i];
    for (k = i + 1; k < n; ++k) s -= L[k][i] * x[k];
    x[i] = s / L[i][i];
  }
  for (j = 0; j < n; ++j) {
    if (!(x[j] >= lower[j] && x[j] <= upper[j])) inside = 0.0;
    at_bound[j] = (x[j] <= lower[j] + @BOUND_TOL@ || x[j] >= upper[j] - @BOUND_TOL@) ? 1.0 : 0.0;
  }
  for (k = 0; k < 6; ++k) {
    double s = 0.0;
    for (j = 0; j < n; ++j) s += J[k * n + j] * x[j];
    achieved[k] = s;
  }
  if (res[0]) for (i = 0; i < n; ++i) for (j = 0; j < n; ++j) res[0][i * n + j] = P[i][j];
  if (res[1]) for (i = 0; i < n; ++i) res[1][i] = c[i];
  if (res[2]) for (i = 0; i < n; ++i) res[2][i] = lower[i];
  if (res[3]) for (i = 0; i < n; ++i) res[3][i] = upper[i];
  if (res[4]) for (i = 0; i < n; ++i) res[4][i] = x[i];
  if (res[5]) for (i = 0; i < 6; ++i) res[5][i] = achieved[i];
  if (res[6]) for (i = 0; i < n; ++i) res[6][i] = at_bound[i];
  if (res[7]) res[7][0] = inside;
  if (res[8]) res[8][0] = smin;
  if (res[9]) res[9][0] = sqrt(d2);
  return 0;
}

/* The whole tick: the kinematics and the twist at q (CasADi's code), then the IK step. */
int @NAME@_cs_tick(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  double pose[7], J[6 * @N@], twist[6];
  casadi_real *kinematics[@KIN_SZ_RES@];
  int i;
  (void)mem;
  if (!arg[0]) return 1;
  kinematics[0] = pose; kinematics[1] = pose + 3; kinematics[2] = J; kinematics[3] = twist;
  for (i = 4; i < @KIN_SZ_RES@; ++i) kinematics[i] = 0;
  if (@NAME@_cs_tick_kinematics(arg, kinematics, iw, w, 0)) return 1;
  if (res[0]) for (i = 0; i < 3; ++i) res[0][i] = pose[i];
  if (res[1]) for (i = 0; i < 4; ++i) res[1][i] = pose[3 + i];
  if (res[2]) for (i = 0; i < 6 * @N@; ++i) res[2][i] = J[i];
  if (res[3]) for (i = 0; i < 6; ++i) res[3][i] = twist[i];
  return @NAME@_tick_ik(arg[0], J, twist, res + 4);
}

/* The IK step alone, at the joint angles, the Jacobian and a twist given (a timed tick: the twist from Python). */
int @NAME@_cs_tick_ik(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  (void)iw; (void)w; (void)mem;
  if (!arg[0] || !arg[1] || !arg[2]) return 1;
  return @NAME@_tick_ik(arg[0], arg[1], arg[2], res);
}
"""

_IK_H = """\
/* @NAME@_cs_tick: the control tick of @TITLE@ (robots.compiled_tick), in CasADi's calling convention. */
int @NAME@_cs_tick(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
#define @NAME@_cs_tick_SZ_ARG @SZ_ARG@
#define @NAME@_cs_tick_SZ_RES 14
#define @NAME@_cs_tick_SZ_IW @SZ_IW@
#define @NAME@_cs_tick_SZ_W @SZ_W@
/* @NAME@_cs_tick_ik: its IK step alone (defined with @NAME@_cs_tick). */
int @NAME@_cs_tick_ik(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
#define @NAME@_cs_tick_ik_SZ_ARG 3
#define @NAME@_cs_tick_ik_SZ_RES 10
#define @NAME@_cs_tick_ik_SZ_IW 0
#define @NAME@_cs_tick_ik_SZ_W 0"""


def _ik_c_code(arm: Arm, ik: DifferentialIK, kinematics_function: ca.Function) -> CCode:
    """The hand-written C of ``NAME_cs_tick`` for this arm and IK (their numbers as constants)."""
    p = ik.parameters
    n = arm.n_joints
    values = {
        "@TITLE@": arm.title, "@N@": str(n), "@POSTURE@": _c_array(p["posture"]), "@LOWER@": _c_array(p["lower"]),
        "@UPPER@": _c_array(p["upper"]), "@VMAX@": _c_array(p["velocity"]), "@WEIGHTS@": _c_array(p["weights"]),
        "@LIMIT_GAIN_OVER_DT@": number(p["limit_gain"] / p["dt"]), "@DAMPING2@": number(p["damping"] ** 2),
        "@MAX_DAMPING2@": number(p["max_damping"] ** 2), "@THRESHOLD@": number(p["singular_threshold"]),
        "@POSTURE_GAIN@": number(p["posture_gain"]), "@POSTURE_WEIGHT@": number(p["posture_weight"]),
        "@ORTHOGONAL@": number(ORTHOGONAL), "@MAX_SWEEPS@": str(MAX_SWEEPS), "@BOUND_TOL@": number(BOUND_TOL),
        "@KIN_SZ_RES@": str(max(4, int(kinematics_function.sz_res()))),
        "@SZ_ARG@": str(max(3, int(kinematics_function.sz_arg()))), "@SZ_IW@": str(int(kinematics_function.sz_iw())),
        "@SZ_W@": str(int(kinematics_function.sz_w())),
    }  # fmt: skip
    definitions, declarations = _IK_C, _IK_H
    for key, value in values.items():
        definitions, declarations = definitions.replace(key, value), declarations.replace(key, value)
    return CCode(declarations=declarations, definitions=definitions, helpers=(("tick_kinematics", kinematics_function),))


def tick_entries(arm: Arm, ik: DifferentialIK, field: Any) -> list[EntryPoint]:
    """The export's functions of the control tick (:func:`_outputs` for their outputs):

    - ``NAME_tick(q, <parameters>, position, ..., damping)``: the whole untimed tick;
    - ``NAME_kinematics(q, position, quaternion, jacobian)`` and ``NAME_tick_ik(q, jacobian,
      twist, P, ..., damping)``: its two ends, around a twist computed elsewhere (a timed tick,
      whose time law runs in Python: :meth:`CompiledTick.control_tick`).

    Raises:
        ParameterError: an arm, or a field, that the tick does not compile.
    """
    if not isinstance(arm, Arm) or not isinstance(ik, DifferentialIK):
        raise ParameterError(f"expected a robots Arm and a DifferentialIK, got {type(arm).__name__}, {type(ik).__name__}")
    if ik.arm is not arm and not _same_arm(ik.arm, arm):
        raise ParameterError(f"the IK was built for {ik.arm.title}, not for {arm.title}")
    compiled = _tick_field(field)
    n = arm.n_joints
    q = ca.SX.sym("q", n)
    symbols = {name: ca.SX.sym(name, size) for name, size, _ in compiled.parameters}
    position, rotation, jacobian = kinematics(arm, q)
    quaternion = quaternion_of_rotation(rotation)
    twist = compiled.twist(position, quaternion, symbols)
    flat = ca.densify(ca.vertcat(*[jacobian[i][j] for i in range(6) for j in range(n)]))
    pose = [ca.densify(ca.vertcat(*position)), ca.densify(ca.vertcat(*quaternion)), flat]
    function = ca.Function("tick_kinematics", [q, *symbols.values()], [*pose, ca.densify(ca.vertcat(*twist))],
                           ["q", *symbols], ["position", "quaternion", "jacobian", "twist"])  # fmt: skip
    outputs = _outputs(n)
    joints = Argument("q", n, True, f"the joint angles [rad] of {arm.title} ({', '.join(arm.joint_names)})")
    arguments = (joints, *(Argument(name, size, False, doc) for name, size, doc in compiled.parameters))
    tick = EntryPoint("tick", arguments, tuple(outputs),
                      f"one control tick of {arm.title}: its kinematics, the field's twist and the IK's QP with its "
                      "unconstrained minimiser", None, _ik_c_code(arm, ik, function))  # fmt: skip
    ik_inputs = (joints, Argument("jacobian", 6 * n, True, outputs[2].doc, (6, n)),
                 Argument("twist", 6, True, "the twist wanted (v [m/s]; omega [rad/s]), world frame"))  # fmt: skip
    ik_step = EntryPoint("tick_ik", ik_inputs, tuple(outputs[4:]),
                         "the tick's IK step alone, at a twist given (a timed tick's, whose time law runs elsewhere)",
                         None, CCode(declarations="", definitions=""))  # fmt: skip
    pose_function = ca.Function("kinematics", [q], pose, ["q"], ["position", "quaternion", "jacobian"])
    kinematics_entry = EntryPoint("kinematics", (joints,), tuple(outputs[:3]),
                                  f"the kinematics of {arm.title}: the gripper pose and Jacobian at q", pose_function)  # fmt: skip
    return [tick, ik_step, kinematics_entry]


def _same_arm(a: Arm, b: Arm) -> bool:
    """Whether two arm models have the same kinematics and limits (the tick bakes them in)."""
    if a.name != b.name or a.frame_name != b.frame_name or a.n_joints != b.n_joints:
        return False
    same = all(np.array_equal(x, y) for x, y in ((a.limits.lower, b.limits.lower), (a.limits.upper, b.limits.upper),
                                                 (a.limits.velocity, b.limits.velocity)))  # fmt: skip
    return same and np.array_equal(a.full_configuration(a.neutral), b.full_configuration(b.neutral))


def _same_ik(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[key], b[key]) for key in a)


def describe_tick(arm: Arm, ik: DifferentialIK) -> list[str]:
    """The header's lines about ``NAME_tick``."""
    p = ik.parameters
    return [
        "",
        f"Control tick: NAME_tick(q, ...) is one tick of {arm.title} (frame {arm.frame_name}) at dt = {number(p['dt'])} s:",
        "  the arm's kinematics (its URDF, example-robot-data, as Pinocchio computes it), the field's untimed twist,",
        "  and robots.ik.DifferentialIK's QP  min |J qdot - twist|_W^2 + lambda^2 |qdot|^2 + rho |N (qdot - k (q_post - q))|^2",
        "  subject to lower <= qdot <= upper, with its unconstrained minimiser. When inside is 1.0 that minimiser",
        "  is the QP's solution; otherwise solve the QP (P, c, lower, upper: a box-constrained QP, e.g. DAQP).",
        (f"  IK: posture gain k {number(p['posture_gain'])} 1/s, weight rho {number(p['posture_weight'])}, damping "
         f"{number(p['damping'])} up to {number(p['max_damping'])} below sigma_min {number(p['singular_threshold'])},"),
        (f"  orientation weight {number(p['weights'][3])}, limit gain {number(p['limit_gain'])}; posture "
         f"{numbers(p['posture'])} rad."),
    ]


# --- the compiled tick ------------------------------------------------------------------------


class _Packed:
    """One packed function of the library with its own buffers: ``inputs`` and ``outputs`` by name (views)."""

    def __init__(self, library: CompiledLibrary, function: str, parameters: dict[str, np.ndarray] | None = None) -> None:
        entry = library.manifest.entry(function)
        self.buffer_in = np.zeros(sum(a["size"] for a in entry["inputs"]))
        self.buffer_out = np.zeros(sum(a["size"] for a in entry["outputs"]))
        self.inputs, self.slices = {}, {}
        start = 0
        for argument in entry["inputs"]:
            self.inputs[argument["name"]] = self.buffer_in[start:start + argument["size"]]
            start += argument["size"]
        start = 0
        for argument in entry["outputs"]:
            self.slices[argument["name"]] = slice(start, start + argument["size"])
            start += argument["size"]
        for name, value in (parameters or {}).items():
            self.inputs[name][:] = value
        self.function = library.packed(function)
        self.pointers = (ctypes.c_void_p(self.buffer_in.ctypes.data), ctypes.c_void_p(self.buffer_out.ctypes.data))
        self.name = function

    def __call__(self) -> np.ndarray:
        """Call it on the inputs in place; a copy of the outputs."""
        if self.function(*self.pointers):
            raise ExportError(f"the compiled {self.name} failed (non-finite joint angles, twist or goal?)")
        return self.buffer_out.copy()


class CompiledTick:
    """A field whose whole control tick is compiled for one arm and one IK (:func:`compile_tick`).

    A task-space field (``goal_position``, ``goal_quaternion``, ``twist``, ``with_goal``,
    ``stepper``) that :func:`robots.playback.play` recognises (:meth:`control_tick`): with
    ``timed=False`` each tick is :meth:`control`, one C call for the kinematics, the untimed
    twist and the IK; timed (play's default), the kinematics and the IK are C calls around the
    primitive's rollout step in Python (its time law), whose field evaluations call the same
    library (:func:`cdsp.export.compiled_primitive`). Its goal is a run-time input: a goal
    change makes no new code.

    Args:
        library: the export holding the ``tick``, ``tick_ik`` and ``kinematics`` functions.
        arm: the arm it was compiled for.
        ik: the IK it was compiled for.
        field: the Python field it computes (its goal is the tick's).
    """

    def __init__(self, library: CompiledLibrary, arm: Arm, ik: DifferentialIK, field: Any) -> None:
        self._library, self._arm, self._ik, self._field = library, arm, ik, field
        self._kind = _tick_field(field)
        self._n = arm.n_joints
        values = self._kind.values(field)
        self._tick = _Packed(library, "tick", values)
        self._kinematics = _Packed(library, "kinematics")
        self._ik_step = _Packed(library, "tick_ik")
        self._twist = library.caller("twist", **values) if library.kind == "pose" else None
        self._timed: Any = None

    @property
    def library(self) -> CompiledLibrary:
        return self._library

    @property
    def field(self) -> Any:
        """The Python field the tick computes."""
        return self._field

    @property
    def arm(self) -> Arm:
        return self._arm

    @property
    def ik(self) -> DifferentialIK:
        return self._ik

    @property
    def goal_position(self) -> np.ndarray:
        """shape (3,) [m]."""
        return self._field.goal_position

    @property
    def goal_quaternion(self) -> np.ndarray:
        """shape (4,) wxyz."""
        return self._field.goal_quaternion

    @property
    def position(self) -> Any:
        """A pose model's position part, compiled (with ``in_certified_region`` for a cdsp-sd one), else None."""
        if self._library.kind == "pose":
            return position_field(self._library, self._field.position.goal, prefix="position_")
        return None

    def in_certified_region(self, positions: Any) -> np.ndarray:
        """Which gripper positions (n, 3) [m] lie in the learned part's certified region (all, without a region)."""
        inside = certified_region_mask(self._field, positions)
        return np.ones(len(np.atleast_2d(positions)), dtype=bool) if inside is None else inside

    def twist(self, position: Any, quaternion: Any) -> tuple[np.ndarray, np.ndarray]:
        """The untimed twist at a pose: the compiled pose twist, else the Python field's."""
        if self._twist is not None:
            return self._twist(position, quaternion)
        return self._field.twist(position, quaternion)

    def stepper(self, position: Any, quaternion: Any, dt: float) -> Any:
        """The primitive's rollout one tick at a time (``robots.fields.tick_stepper``): a pose model's on the
        compiled field (:func:`cdsp.export.compiled_primitive`), a held orientation's as the Python field's."""
        if self._library.kind != "pose":
            make = getattr(self._field, "stepper", None)
            return None if make is None else make(position, quaternion, dt)
        if self._timed is None:
            from cdsp.export import compiled_primitive

            self._timed = compiled_primitive(self._library, self._field)
        return self._timed.stepper(position, quaternion, dt)

    def with_goal(self, position: Any | None = None, quaternion: Any | None = None) -> CompiledTick:
        """The same compiled tick towards another goal (the Python field's ``with_goal``; no new code)."""
        return CompiledTick(self._library, self._arm, self._ik, self._field.with_goal(position=position, quaternion=quaternion))

    def _step(self, out: np.ndarray, slices: dict[str, slice], jacobian: np.ndarray, twist: np.ndarray) -> IkStep:
        """The IK step from the C outputs: the unconstrained minimiser, else DAQP on the QP (:meth:`DifferentialIK.solve`)."""
        sigma_min = float(out[slices["sigma_min"]][0])
        if out[slices["inside"]][0] > 0.5:
            return IkStep(qdot=out[slices["qdot"]], twist=twist, achieved=out[slices["achieved"]],
                          at_bound=out[slices["at_bound"]] > 0.5, sigma_min=sigma_min)  # fmt: skip
        n = self._n
        problem = IkProblem(P=out[slices["P"]].reshape(n, n), c=out[slices["c"]], lower=out[slices["lower"]],
                            upper=out[slices["upper"]], sigma_min=sigma_min, damping=float(out[slices["damping"]][0]))  # fmt: skip
        qdot = self._ik.solve(problem)
        at_bound = (qdot <= problem.lower + BOUND_TOL) | (qdot >= problem.upper - BOUND_TOL)
        return IkStep(qdot=qdot, twist=twist, achieved=jacobian.reshape(6, n) @ qdot, at_bound=at_bound,
                      sigma_min=sigma_min)  # fmt: skip

    def control(self, q: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, IkStep]:
        """One untimed tick at the joint angles ``q`` (n,) [rad]: ``(position, quaternion, twist, step)``.

        What ``Arm.pose_and_jacobian``, the field's ``twist`` and :meth:`DifferentialIK.step`
        return, from one C call; the QP goes to :meth:`DifferentialIK.solve` (DAQP) only when
        the unconstrained minimiser leaves the bounds. Not thread-safe (shared buffers).

        Raises:
            ExportError: the C function failed (a non-finite state).
        """
        tick = self._tick
        tick.inputs["q"][:] = q
        out = tick()
        s = tick.slices
        twist = out[s["twist"]]
        return out[s["position"]], out[s["quaternion"]], twist, self._step(out, s, out[s["jacobian"]], twist)

    def timed_control(self, stepper: Any) -> Any:
        """A timed tick around ``stepper`` (the primitive's rollout, one step per tick): ``control(q)`` as :meth:`control`.

        The kinematics in C, ``stepper.twist(position, quaternion)`` in Python (the time law; it
        moves the stepper's clock), the IK in C (DAQP when a bound is active).
        """
        kinematics, ik_step = self._kinematics, self._ik_step
        q_in, jacobian_in, twist_in = ik_step.inputs["q"], ik_step.inputs["jacobian"], ik_step.inputs["twist"]
        kin_q = kinematics.inputs["q"]
        ks, s = kinematics.slices, ik_step.slices
        position_slice, quaternion_slice, jacobian_slice = ks["position"], ks["quaternion"], ks["jacobian"]

        def control(q: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, IkStep]:
            kin_q[:] = q
            pose = kinematics()
            position, quaternion, jacobian = pose[position_slice], pose[quaternion_slice], pose[jacobian_slice]
            v, omega = stepper.twist(position, quaternion)
            q_in[:] = q
            jacobian_in[:] = jacobian
            twist_in[:3] = v
            twist_in[3:] = omega
            out = ik_step()
            twist = twist_in.copy()
            return position, quaternion, twist, self._step(out, s, jacobian, twist)

        return control

    def problem(self, q: Any) -> tuple[np.ndarray, IkProblem]:
        """The compiled tick's Jacobian (6, n) and QP at ``q``, to compare with ``DifferentialIK.build``."""
        tick = self._tick
        tick.inputs["q"][:] = q
        out, s, n = tick(), tick.slices, self._n
        return out[s["jacobian"]].reshape(6, n), IkProblem(
            P=out[s["P"]].reshape(n, n), c=out[s["c"]], lower=out[s["lower"]], upper=out[s["upper"]],
            sigma_min=float(out[s["sigma_min"]][0]), damping=float(out[s["damping"]][0]))  # fmt: skip

    def control_tick(self, arm: Arm, ik: DifferentialIK, stepper: Any = None) -> Any:
        """What :func:`robots.playback.play` calls at each tick: :meth:`control`, or with the rollout's
        ``stepper`` (a timed tick) :meth:`timed_control`; checked to be ``arm``'s and ``ik``'s tick.

        Raises:
            ParameterError: another arm, or an IK with other numbers, than the tick was compiled for.
        """
        if arm is not self._arm and not _same_arm(arm, self._arm):
            raise ParameterError(f"this compiled tick was generated for {self._arm.title} (frame {self._arm.frame_name}), "
                                 f"not for {arm.title} (frame {arm.frame_name}): compile one for it")  # fmt: skip
        if ik is not self._ik and not _same_ik(ik.parameters, self._ik.parameters):
            raise ParameterError("this compiled tick was generated for another IK (its dt, posture, gains or limits "
                                 "differ): compile one with that DifferentialIK, or play with the tick's own (tick.ik)")
        return self.control if stepper is None else self.timed_control(stepper)

    def __repr__(self) -> str:
        return f"CompiledTick({self._library.name!r}, arm={self._arm.name!r}, goal_position={self.goal_position.tolist()})"


def compile_tick(arm: Arm, field: Any, ik: DifferentialIK | None = None, *, dt: float = 0.01, name: str = "cdsp_tick",
                 compiler: str | None = None) -> CompiledTick:  # fmt: skip
    """Export ``field``'s model with the whole control tick of ``arm`` and ``ik``, build it, load it.

    Args:
        arm: the arm (its kinematics and limits are compiled in).
        field: a pose model (cdsp, seds, cdsp-sd parts), or a :class:`robots.fields.HeldOrientation`
            over a 3-D position model or a :class:`PlanarField` of a 2-D one (the draw demo's).
        ik: the IK (default ``DifferentialIK(arm, dt=dt)``, what ``play`` makes).
        dt: the control period [s], when ``ik`` is not given.
        name: the C prefix.
        compiler: the C compiler (default ``$CC``, cc, gcc or clang).

    Raises:
        ParameterError: an arm or a field the tick does not compile.
        CompilerError: no C compiler, or the build failed.
    """
    ik = DifferentialIK(arm, dt=dt) if ik is None else ik
    compiled = _tick_field(field)
    entries = tick_entries(arm, ik, field)
    library = compile_primitive(compiled.model, compiler=compiler, name=name, extra_entries=entries,
                                extra_description=describe_tick(arm, ik))  # fmt: skip
    return CompiledTick(library, arm, ik, field)


__all__ = ["CompiledTick", "compile_tick", "kinematics", "quaternion_of_rotation", "tick_entries"]
