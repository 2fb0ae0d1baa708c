"""Differential inverse kinematics: a desired twist -> joint velocities within the limits.

One step solves a small quadratic program over the n joint velocities ``qdot`` (7 for Baxter and
the Panda, 6 for the UR5):

.. math::
    \\min_{\\dot q}\\; \\|J \\dot q - \\xi\\|_W^2 + \\lambda^2 \\|\\dot q\\|^2
        + \\rho\\, \\|N (\\dot q - \\dot q_{post})\\|^2
    \\quad \\text{s.t.}\\quad \\underline{b} \\le \\dot q \\le \\overline{b}

- ``xi`` (6,) is the twist ``[v; omega]`` the field asks for (world frame), ``J`` the
  ``LOCAL_WORLD_ALIGNED`` frame Jacobian, ``W`` weights position against orientation rows.
- ``lambda`` is an adaptive damping (small everywhere, growing as the smallest singular
  value of ``J`` falls below a threshold): measured during development, a fixed 0.05 drifts
  at Baxter's untucked pose (smallest singular value about 0.08-0.2) while 0.01 tracks
  (docs/design.md#the-baxter-control-tick).
- ``N = I - J^+ J`` projects onto the null space of ``J``; ``qdot_post = k (q_post - q)``
  pulls towards a posture. Because the posture term only sees null-space motion, it never
  biases the task (no steady-state error at the goal), unlike a plain weighted posture cost.
  A 6-joint arm (the UR5) has no null space away from singularities: the term is zero there.
- the bounds keep both the joint velocity and the next position within the limits:
  ``max(-v_max, g (q_min - q) / dt) <= qdot <= min(v_max, g (q_max - q) / dt)`` with
  ``0 < g <= 1``, so ``q + dt qdot`` stays inside ``[q_min, q_max]`` after an Euler step.
  The box always contains 0 when ``q`` is within its limits: the problem is always feasible.

The QP has n variables and box constraints only. When its unconstrained minimiser lies
within the box, that is its solution (one n x n linear solve); otherwise it is solved by DAQP
(a dual active-set solver written for such small dense problems) through qpsolvers, about
20 us per solve on this machine. pin-pink would build the same problem with more machinery per tick (task and
limit objects, a configuration copy); a tick here must stay well under 0.5 ms.
As in pink, building (:meth:`DifferentialIK.build`, an inspectable :class:`IkProblem`) and
solving (:meth:`DifferentialIK.solve`) are separate.

The compiled control tick (:mod:`robots.compiled_tick`) builds this same problem in C, with
this same formulation: the singular values and the row space of ``J`` (for the damping and
``N``) by one-sided Jacobi rotations instead of LAPACK's SVD, the unconstrained minimiser by
a Cholesky solve instead of an LU one; both agree with the code here to rounding (its tests
hold the QP to 1e-11 and whole playbacks to 1e-9 rad), and DAQP, when a bound is active, is
called from Python on the problem it built. A change to the problem here must be made there
too (:attr:`DifferentialIK.parameters` are the numbers it bakes in).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import qpsolvers

from cdsp.exceptions import ParameterError, SolverError
from robots.arm import Arm


@dataclasses.dataclass(frozen=True, eq=False)
class IkProblem:
    """``min 1/2 x^T P x + c^T x  s.t.  lower <= x <= upper`` over joint velocities x [rad/s].

    Attributes:
        P: shape (n, n), symmetric positive definite.
        c: shape (n,).
        lower: shape (n,) [rad/s].
        upper: shape (n,) [rad/s].
        sigma_min: smallest singular value of the Jacobian (how close to a singularity).
        damping: the lambda used [m, or rad].
    """

    P: np.ndarray
    c: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    sigma_min: float
    damping: float


@dataclasses.dataclass(frozen=True, eq=False)
class IkStep:
    """The result of one IK step.

    Attributes:
        qdot: shape (n,) [rad/s], within the velocity limits and the position-derived bounds.
        twist: shape (6,), the twist asked for ``[v; omega]`` [m/s, rad/s].
        achieved: shape (6,), ``J qdot``: the twist the joints produce.
        at_bound: shape (n,) bool, joints whose velocity sits on a bound (a limit is active).
        sigma_min: smallest singular value of the Jacobian.
    """

    qdot: np.ndarray
    twist: np.ndarray
    achieved: np.ndarray
    at_bound: np.ndarray
    sigma_min: float

    @property
    def tracking_error(self) -> float:
        """``|achieved - twist|``: how much of the request the limits or the damping refused."""
        return float(np.linalg.norm(self.achieved - self.twist))


class DifferentialIK:
    """Velocity IK for one arm (see the module docstring for the problem solved).

    Args:
        arm: the arm model (its limits are used).
        dt: control period [s] (for the position-limit bounds).
        posture: shape (n,) [rad], the null-space posture; default the arm's neutral posture.
        posture_gain: k [1/s] of the posture velocity ``k (q_post - q)``.
        posture_weight: rho, weight of the null-space posture term.
        damping: lambda floor [m]; the adaptive part adds up to ``max_damping``.
        max_damping: lambda reached at a singularity.
        singular_threshold: smallest singular value below which the damping grows.
        orientation_weight: weight of the angular rows against the linear rows of the task.
        limit_gain: g in (0, 1]: fraction of the distance to a position limit that one step may cover.
        solver: a qpsolvers backend name.
    """

    def __init__(
        self,
        arm: Arm,
        *,
        dt: float = 0.01,
        posture: Any | None = None,
        posture_gain: float = 1.0,
        posture_weight: float = 1.0,
        damping: float = 1e-2,
        max_damping: float = 0.1,
        singular_threshold: float = 0.05,
        orientation_weight: float = 1.0,
        limit_gain: float = 0.5,
        solver: str = "daqp",
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be a positive number of seconds, got {dt}")
        if not 0 < limit_gain <= 1:
            raise ParameterError(f"limit_gain must be in (0, 1], got {limit_gain}")
        for name, value in (("posture_gain", posture_gain), ("posture_weight", posture_weight), ("damping", damping),
                            ("max_damping", max_damping), ("singular_threshold", singular_threshold),
                            ("orientation_weight", orientation_weight)):  # fmt: skip
            if not (np.isfinite(value) and value >= 0):
                raise ParameterError(f"{name} must be a finite number >= 0, got {value}")
        if damping <= 0:
            raise ParameterError(f"damping must be > 0 (it keeps the QP strictly convex), got {damping}")
        if solver not in qpsolvers.available_solvers:
            raise ParameterError(f"QP solver {solver!r} is not installed; available: {', '.join(qpsolvers.available_solvers)}")
        self._arm = arm
        self._dt = float(dt)
        self._posture = arm.neutral.copy() if posture is None else arm.check_configuration(posture, "posture")
        self._posture_gain = float(posture_gain)
        self._posture_weight = float(posture_weight)
        self._damping = float(damping)
        self._max_damping = float(max_damping)
        self._singular_threshold = float(singular_threshold)
        self._weights = np.array([1.0, 1.0, 1.0] + [float(orientation_weight)] * 3)
        self._limit_gain = float(limit_gain)
        self._solver = solver
        limits = arm.limits
        self._lower, self._upper, self._vmax = limits.lower, limits.upper, limits.velocity
        self._identity = np.eye(arm.n_joints)

    @property
    def arm(self) -> Arm:
        """The arm model."""
        return self._arm

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self._dt

    @property
    def posture(self) -> np.ndarray:
        """The null-space posture (n,) [rad] (a copy)."""
        return self._posture.copy()

    @property
    def parameters(self) -> dict[str, Any]:
        """Every number of the problem (copies): what the compiled tick (:mod:`robots.compiled_tick`) bakes into
        its C code, and compares to tell whether it computes this IK's steps."""
        return {
            "dt": self._dt, "posture": self._posture.copy(), "posture_gain": self._posture_gain,
            "posture_weight": self._posture_weight, "damping": self._damping, "max_damping": self._max_damping,
            "singular_threshold": self._singular_threshold, "weights": self._weights.copy(),
            "limit_gain": self._limit_gain, "lower": self._lower.copy(), "upper": self._upper.copy(),
            "velocity": self._vmax.copy(), "solver": self._solver,
        }  # fmt: skip

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint-velocity bounds (n,), (n,) [rad/s] at ``q`` from the velocity and position limits."""
        g = self._limit_gain / self._dt
        lower = np.maximum(-self._vmax, g * (self._lower - q))
        upper = np.minimum(self._vmax, g * (self._upper - q))
        # q is within its limits, so lower <= 0 <= upper up to rounding; keep the box non-empty.
        return np.minimum(lower, 0.0), np.maximum(upper, 0.0)

    def build(self, q: np.ndarray, jacobian: np.ndarray, twist: np.ndarray) -> IkProblem:
        """Build the QP of one step.

        Args:
            q: shape (n,) [rad], within the limits.
            jacobian: shape (6, n), rows ``[v; omega]`` (world frame).
            twist: shape (6,) ``[v; omega]`` [m/s, rad/s].
        """
        _, sigma, vt = np.linalg.svd(jacobian)
        sigma_min = float(sigma[-1])
        damping2 = self._damping**2
        if sigma_min < self._singular_threshold:
            damping2 += self._max_damping**2 * (1.0 - (sigma_min / self._singular_threshold) ** 2)
        # Null space of J: the right singular vectors beyond its (numerical) rank.
        rank = int(np.sum(sigma > 1e-9 * max(1.0, sigma[0])))
        null_basis = vt[rank:]
        projector = null_basis.T @ null_basis
        weighted = jacobian.T * self._weights
        posture_velocity = self._posture_gain * (self._posture - q)
        P = weighted @ jacobian + damping2 * self._identity + self._posture_weight * projector
        c = -(weighted @ twist) - self._posture_weight * (projector @ posture_velocity)
        lower, upper = self.bounds(q)
        return IkProblem(P=P, c=c, lower=lower, upper=upper, sigma_min=sigma_min, damping=float(np.sqrt(damping2)))

    def solve(self, problem: IkProblem) -> np.ndarray:
        """Solve a built problem; joint velocities (n,) [rad/s], clipped to the bounds.

        Raises:
            SolverError: the QP solver returned no solution (cannot happen for a problem built
                at a configuration within the limits; kept as a guard with the solver named).
        """
        # A strictly convex QP whose unconstrained minimiser lies inside the box has that
        # minimiser as its solution: the solver is needed only when a bound is active.
        qdot = np.linalg.solve(problem.P, -problem.c)
        if np.all(qdot >= problem.lower) and np.all(qdot <= problem.upper):
            return qdot
        qdot = qpsolvers.solve_qp(problem.P, problem.c, lb=problem.lower, ub=problem.upper, solver=self._solver)
        if qdot is None or not np.all(np.isfinite(qdot)):
            raise SolverError(f"the IK QP ({self._solver}) found no solution", status="no_solution", iterations=0)
        # The solver meets the bounds to its tolerance (~1e-9); clip so the limits hold exactly.
        return np.clip(qdot, problem.lower, problem.upper)

    def step(self, q: np.ndarray, twist: np.ndarray, jacobian: np.ndarray | None = None) -> IkStep:
        """One IK step: the joint velocities that best produce ``twist`` at ``q``.

        Args:
            q: shape (n,) [rad], within the limits.
            twist: shape (6,) ``[v; omega]`` [m/s, rad/s], world frame.
            jacobian: shape (6, n) at ``q`` if already computed (the control loop has it).
        """
        if jacobian is None:
            _, _, jacobian = self._arm.pose_and_jacobian(np.asarray(q, dtype=np.float64))
        problem = self.build(q, jacobian, twist)
        qdot = self.solve(problem)
        tol = 1e-9
        at_bound = (qdot <= problem.lower + tol) | (qdot >= problem.upper - tol)
        return IkStep(qdot=qdot, twist=twist, achieved=jacobian @ qdot, at_bound=at_bound, sigma_min=problem.sigma_min)
