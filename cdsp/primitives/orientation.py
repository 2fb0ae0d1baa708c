"""Orientation primitives: a contracting field in the tangent space at the goal orientation.

With goal ``q*`` the state is the rotation vector ``e = 2 log(conj(q*) q)`` (the rotation from
the goal to ``q``, in the goal's frame). The primitive learns ``edot = f(e)`` with the same
machinery as positions (:func:`cdsp.fit` on 3-D "positions" ``e`` with goal ``0``) and
reproduces ``q = q* exp(e / 2)``, which is unit by construction; contraction of ``f`` makes
``e -> 0``, i.e. ``q -> q*``, from every start. Changing the goal orientation only changes
``q*``: the learned field is kept, as for a position primitive.

By default a fitted primitive also carries a :class:`~cdsp.timing.time_law.TimeLaw`: rollouts then
follow the demonstrations' timing along the field's paths (a bounded positive speed factor,
which keeps the certificate at a lower rate while the law runs, and the field itself
afterwards). :meth:`OrientationPrimitive.angular_velocity` is always the field itself.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates.checker import FieldCertificate
from cdsp.exceptions import ParameterError
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.rollout import (
    Schedule,
    Stepper,
    Track,
    check_schedule,
    checked_events,
    run,
    step_schedule,
)
from cdsp.primitives.timed import TimeLawHolder, checked_time_law
from cdsp.spaces import quaternion as quat
from cdsp.spaces.quaternion import left_jacobian
from cdsp.spaces.unit_quaternion import UnitQuaternionSpace
from cdsp.timing.time_law import TimeLaw

#: The chart of every orientation primitive.
UNIT_QUATERNIONS = UnitQuaternionSpace()

#: Default convergence tolerance of :meth:`OrientationPrimitive.rollout` [rad].
DEFAULT_TOL = 1e-4


@dataclasses.dataclass(frozen=True, eq=False)
class OrientationRollout:
    """A reproduction of orientations.

    Attributes:
        t: shape (m,) [s], from 0.
        q: unit quaternions, shape (m, 4), or (m, p, 4) for p starts rolled out together.
        angular_velocity: world-frame angular velocity at each state [rad/s], like ``q`` with 3.
        goal: shape (m, 4): the goal orientation in force at each step.
        converged: every final orientation is within ``tol`` of the final goal.
        tol: the tolerance [rad].
    """

    t: np.ndarray
    q: np.ndarray
    angular_velocity: np.ndarray
    goal: np.ndarray
    converged: bool
    tol: float

    @property
    def final_angle(self) -> float:
        """Largest angle [rad] between a final orientation and the final goal."""
        return float(np.max(quat.distance(self.q[-1], self.goal[-1])))


class OrientationPrimitive(TimeLawHolder):
    """``edot = f(e)``, ``e = 2 log(conj(q*) q)`` [rad], reproduced as ``q = q* exp(e/2)``.

    Args:
        field: a learned 3-D position primitive with goal 0, in radians and seconds.
        goal: the goal orientation ``q*``, unit, (w, x, y, z).
        info: what produced the model (demonstrations, fit time, ...).
        time_law: the demonstrations' timing for rollouts (None: the field's own speed).

    Raises:
        ParameterError: a field that is not a 3-D position primitive centred at ``e = 0``, a goal
            that is not one unit quaternion, or a time law that does not fit the field.
    """

    #: The model-file kind (:mod:`cdsp.io`).
    kind = "orientation"

    def __init__(self, field: PositionPrimitive, goal: Any, info: Mapping[str, Any] | None = None,
                 time_law: TimeLaw | None = None) -> None:  # fmt: skip
        if not isinstance(field, PositionPrimitive) or field.dim != 3:
            raise ParameterError(f"an orientation field must be a 3-D position primitive, got {field!r}")
        if np.any(field.goal != 0.0):
            raise ParameterError(f"an orientation field must have its equilibrium at e = 0, got {field.goal}")
        self._field = field
        goal = UNIT_QUATERNIONS.check_goal(goal, "goal quaternion")
        self._goal = readonly_copy(goal)
        self._goal_tuple = tuple(float(value) for value in goal)
        self._goal_matrix = quat.to_matrix(goal).tolist()
        self._info = dict(info or {})
        self._time_law = checked_time_law(time_law, field)

    # --- read-only views -------------------------------------------------------------
    @property
    def goal(self) -> np.ndarray:
        """Goal orientation, shape (4,), (w, x, y, z)."""
        return self._goal

    @property
    def field(self) -> PositionPrimitive:
        """The learned tangent-space field ``f`` (radians, seconds)."""
        return self._field

    @property
    def method(self) -> str:
        return self._field.method

    @property
    def certified(self) -> bool:
        """Whether the field's certificate check passed."""
        return self._field.certified

    @property
    def certificate(self) -> FieldCertificate | None:
        """The field's certificate (None for uncertified methods)."""
        return self._field.certificate

    @property
    def certified_margin(self) -> float | None:
        """The field's certified margin (negative: contracting); None for uncertified methods."""
        return self._field.certified_margin

    @property
    def info(self) -> dict[str, Any]:
        return dict(self._info)

    def with_goal(self, goal: Any) -> OrientationPrimitive:
        """The same field (and time law) around a new goal orientation."""
        return OrientationPrimitive(self._field, goal, self._info, self._time_law)

    def _timed_field(self) -> PositionPrimitive:
        return self._field

    def _with_checked_time_law(self, time_law: TimeLaw | None) -> OrientationPrimitive:
        return OrientationPrimitive(self._field, self._goal, self._info, time_law)

    # --- evaluation ------------------------------------------------------------------
    def tangent(self, q: Any) -> np.ndarray:
        """``e = 2 log(conj(q*) q)`` on the shortest arc, shape (3,) or (n, 3) [rad]."""
        q = UNIT_QUATERNIONS.check_states(q, "q")
        return UNIT_QUATERNIONS.to_tangent(q, self._goal)

    def _omega(self, e: np.ndarray, goal: np.ndarray) -> np.ndarray:
        edot = self._field.velocity(e)
        spatial = np.einsum("nij,nj->ni", left_jacobian(e), edot)
        return spatial @ quat.to_matrix(goal).T

    def angular_velocity(self, q: Any) -> np.ndarray:
        """Desired world-frame angular velocity at orientation(s) ``q`` [rad/s].

        ``omega = R(q*) J(e) f(e)`` with ``J`` the SO(3) left Jacobian: the exact angular
        velocity of ``q = q* exp(e/2)`` when ``e`` moves with ``f``.

        Args:
            q: shape (4,) or (n, 4), unit.

        Returns:
            shape (3,) or (n, 3).
        """
        if np.shape(q) == (4,):
            return self._angular_velocity_one(q)
        q = UNIT_QUATERNIONS.check_states(q, "q")
        e = np.atleast_2d(UNIT_QUATERNIONS.to_tangent(q, self._goal))
        out = self._omega(e, self._goal)
        return out[0] if q.ndim == 1 else out

    def _angular_velocity_one(self, q: Any) -> np.ndarray:
        """:meth:`angular_velocity` for one quaternion in scalar arithmetic.

        A robot calls this at every control tick; numpy's per-call overhead on (4,) arrays
        made it ~6x slower than the learned field's own evaluation. The tests check it
        against the batched path.
        """
        try:
            w, x, y, z = (float(value) for value in q)
        except (TypeError, ValueError):
            raise ParameterError(f"expected q to be 4 numbers (w, x, y, z), got {q!r}") from None
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not math.isfinite(norm) or abs(norm - 1.0) > quat.UNIT_TOL:
            raise ParameterError(f"q is not unit: norm {norm:.6g} (cdsp expects a finite unit quaternion w, x, y, z)")
        e = tangent_one((w, x, y, z), self._goal_tuple)
        vx, vy, vz = (float(value) for value in self._field.field_velocity(np.array([e]), self._field.goal)[0])
        # J(e) v = v + c1 (e x v) + c2 (e x (e x v))
        ex, ey, ez = e
        theta = math.sqrt(ex * ex + ey * ey + ez * ez)
        if theta < 1e-6:
            c1, c2 = 0.5 - theta * theta / 24.0, 1.0 / 6.0 - theta * theta / 120.0
        else:
            c1 = (1.0 - math.cos(theta)) / theta**2
            c2 = (theta - math.sin(theta)) / theta**3
        cx, cy, cz = ey * vz - ez * vy, ez * vx - ex * vz, ex * vy - ey * vx
        ccx, ccy, ccz = ey * cz - ez * cy, ez * cx - ex * cz, ex * cy - ey * cx
        jx, jy, jz = vx + c1 * cx + c2 * ccx, vy + c1 * cy + c2 * ccy, vz + c1 * cz + c2 * ccz
        r = self._goal_matrix
        return np.array([
            r[0][0] * jx + r[0][1] * jy + r[0][2] * jz,
            r[1][0] * jx + r[1][1] * jy + r[1][2] * jz,
            r[2][0] * jx + r[2][1] * jy + r[2][2] * jz,
        ])  # fmt: skip

    def rollout(
        self,
        q0: Any,
        dt: float,
        n_steps: int | None = None,
        *,
        until_converged: bool = False,
        tol: float = DEFAULT_TOL,
        max_steps: int = 200_000,
        goal_changes: Mapping[int, Any] | None = None,
        pushes: Mapping[int, Any] | None = None,
        duration: float | None = None,
    ) -> OrientationRollout:
        """Reproduce from ``q0``: explicit Euler on ``e``, then ``q = q* exp(e/2)``.

        With a :attr:`time_law`, the step is ``rho f(e)`` (split into ``ceil(rho)`` Euler
        steps where ``rho > 1``) for the law's duration, then ``f(e)``; a coupled law also
        pulls towards the nominal reproduction until its end or the first push or goal
        change (:mod:`cdsp.timing.time_law`; the angular velocities include the pull). A ``dt`` above
        the field's :attr:`~cdsp.primitives.position.PositionPrimitive.euler_dt_limit` is split into equal
        sub-steps (the result keeps ``dt``), as for a position primitive.

        Args:
            q0: shape (4,), or (p, 4) for p starts rolled out together.
            dt: step [s].
            n_steps: number of steps; needed unless ``until_converged``.
            until_converged: stop once every orientation is within ``tol`` of the goal.
            tol: convergence tolerance [rad].
            max_steps: cap for ``until_converged`` without ``n_steps``.
            goal_changes: {step: new goal quaternion}, in force from that step on.
            pushes: {step: world-frame rotation vector [rad]} applied to the orientation at
                that step (a push).
            duration: the time law's duration for this rollout [s] (default the
                demonstrations' mean); ignored without a time law.

        Returns:
            The :class:`OrientationRollout`; every ``q`` is unit to machine precision.

        Raises:
            ParameterError: bad arguments, or a ``dt`` too far beyond the field's step limit.
            RolloutError: a certified field's rollout diverged (see :func:`cdsp.primitives.rollout.diverged`).
        """
        schedule = check_schedule(dt, n_steps, until_converged, max_steps, duration)
        track = self._track(q0, "q0", schedule, tol, goal_changes, pushes)
        run([track], schedule)
        return self._result(track)

    def stepper(self, q0: Any, dt: float, *, duration: float | None = None) -> Stepper:
        """This primitive's rollout from ``q0`` (4,), one step per call: what a robot's control tick runs.

        ``stepper.advance(q)`` is the rollout's step from a measured orientation (a unit
        quaternion; time law, coupling and sub-steps included), ``stepper.restart(q, goal)`` a
        push or a goal change (:class:`cdsp.primitives.rollout.Stepper`).

        Raises:
            ParameterError: bad ``q0``, ``dt`` or ``duration``.
        """
        return Stepper(self._track(q0, "q0", step_schedule(dt, duration), DEFAULT_TOL, None, None))

    def _track(self, starts: Any, name: str, schedule: Schedule, tol: float, goal_changes: Mapping[int, Any] | None,
               pushes: Mapping[int, Any] | None) -> Track:  # fmt: skip
        """The rollout loop's track from ``starts`` (called ``name`` in messages); checks them and the events."""
        chart = UNIT_QUATERNIONS
        return Track(field=self._field, chart=chart, starts=chart.check_states(starts, name), goal=self._goal,
                     goal_changes=checked_events(goal_changes, chart.check_goal, "goal_changes"),
                     pushes=checked_events(pushes, chart.check_push, "pushes"), tol=float(tol),
                     time_law=self._time_law, certified=self.certified, schedule=schedule)  # fmt: skip

    def _result(self, track: Track) -> OrientationRollout:
        """The :class:`OrientationRollout` of a finished track: quaternions and world-frame angular velocities."""
        e_all = np.array(track.states)
        goal_all = np.array(track.goals)
        q_all = quat.multiply(goal_all[:, None, :], quat.exp(0.5 * e_all))
        q_all /= np.linalg.norm(q_all, axis=-1, keepdims=True)
        # q = q* exp(e/2) may change sign where the goal changes: keep each path continuous.
        q_all = quat.make_continuous(q_all)
        with np.errstate(over="ignore", invalid="ignore"):  # an uncertified (gmr) field may diverge
            spatial = np.einsum("mpij,mpj->mpi", left_jacobian(e_all), np.array(track.velocities))
            omega = np.einsum("mij,mpj->mpi", quat.to_matrix(goal_all), spatial)
        single = track.single
        return OrientationRollout(
            t=readonly_copy(track.dt * np.arange(len(e_all))),
            q=readonly_copy(q_all[:, 0] if single else q_all),
            angular_velocity=readonly_copy(omega[:, 0] if single else omega),
            goal=readonly_copy(goal_all),
            converged=track.converged(q_all[-1]),
            tol=track.tol,
        )

    # --- serialisation ---------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able description; see :func:`cdsp.io.save` (kind ``"orientation"``)."""
        from cdsp.io import nested_to_dict, to_jsonable

        law = None if self._time_law is None else self._time_law.to_dict()
        return {"goal": self._goal.tolist(), "field": nested_to_dict(self._field), "info": to_jsonable(self._info, "info"),
                "time_law": law}  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> OrientationPrimitive:
        """Inverse of :meth:`to_dict` (the field re-checks its certificate)."""
        from cdsp.io import nested_from_dict

        law = data.get("time_law")  # absent from files written before time laws
        law = None if law is None else TimeLaw.from_dict(law)
        return cls(nested_from_dict(data["field"]), np.asarray(data["goal"], dtype=np.float64), data.get("info"), law)

    def __repr__(self) -> str:
        timing = "" if self._time_law is None else f", time_law={self._time_law!r}"
        return f"OrientationPrimitive(goal={np.round(self._goal, 4).tolist()}, field={self._field!r}{timing})"


def tangent_one(q: tuple[float, float, float, float], goal: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """``e = 2 log(conj(q*) q)`` on the shortest arc for one quaternion, in scalar arithmetic (the control tick's).

    :meth:`cdsp.spaces.unit_quaternion.UnitQuaternionSpace.to_tangent` to rounding; numpy's per-call
    overhead on (4,) arrays costs ~50 us a call, this ~1 us.
    """
    w, x, y, z = q
    gw, gx, gy, gz = goal
    # r = conj(q*) q, on the shortest arc
    rw = gw * w + gx * x + gy * y + gz * z
    rx = gw * x - gx * w - gy * z + gz * y
    ry = gw * y + gx * z - gy * w - gz * x
    rz = gw * z - gx * y + gy * x - gz * w
    if rw < 0.0:
        rw, rx, ry, rz = -rw, -rx, -ry, -rz
    s = math.sqrt(rx * rx + ry * ry + rz * rz)
    scale = 2.0 / max(rw, 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, rw) / s
    return (scale * rx, scale * ry, scale * rz)


def _half_exp(e: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """``exp(e / 2)``, the unit quaternion of the rotation vector ``e``."""
    ex, ey, ez = e
    theta = math.sqrt(ex * ex + ey * ey + ez * ez)
    scale = 0.5 - theta * theta / 48.0 if theta < 1e-8 else math.sin(0.5 * theta) / theta
    return (math.cos(0.5 * theta), scale * ex, scale * ey, scale * ez)


def turn_one(e_from: tuple[float, float, float], e_to: tuple[float, float, float],
             goal_matrix: list[list[float]]) -> tuple[float, float, float]:  # fmt: skip
    """The world-frame rotation vector from ``q* exp(e_from / 2)`` to ``q* exp(e_to / 2)``, scalar arithmetic.

    ``2 log(q_to conj(q_from)) = R(q*) 2 log(exp(e_to / 2) exp(-e_from / 2))`` (shortest arc);
    ``goal_matrix`` is ``R(q*)`` as nested lists.
    """
    aw, ax, ay, az = _half_exp(e_to)
    bw, bx, by, bz = _half_exp(e_from)
    # r = a conj(b)
    rw = aw * bw + ax * bx + ay * by + az * bz
    rx = -aw * bx + ax * bw - ay * bz + az * by
    ry = -aw * by + ax * bz + ay * bw - az * bx
    rz = -aw * bz - ax * by + ay * bx + az * bw
    if rw < 0.0:
        rw, rx, ry, rz = -rw, -rx, -ry, -rz
    s = math.sqrt(rx * rx + ry * ry + rz * rz)
    scale = 2.0 / max(rw, 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, rw) / s
    vx, vy, vz = scale * rx, scale * ry, scale * rz
    r = goal_matrix
    return (r[0][0] * vx + r[0][1] * vy + r[0][2] * vz,
            r[1][0] * vx + r[1][1] * vy + r[1][2] * vz,
            r[2][0] * vx + r[2][1] * vy + r[2][2] * vz)  # fmt: skip


def hold_orientation(goal: Any, rate: float = 2.0) -> OrientationPrimitive:
    """A primitive that turns straight back to ``goal``: ``edot = -rate e`` (contracting, M = I).

    For tasks whose demonstrations keep one orientation (for example a pen held vertical).

    Args:
        goal: unit quaternion (w, x, y, z).
        rate: convergence rate [1/s].
    """
    from cdsp.data.gaussian_mixture import GaussianMixture
    from cdsp.primitives.position import PositionPrimitive

    if not (np.isfinite(rate) and rate > 0):
        raise ParameterError(f"rate must be positive, got {rate}")
    mixture = GaussianMixture(priors=np.ones(1), means=np.zeros((1, 3)), covariances=np.eye(3)[None])
    field = PositionPrimitive(
        goal=np.zeros(3), length_scale=1.0, time_scale=1.0, mixture=mixture, a=-rate * np.eye(3)[None],
        metric=np.eye(3), gamma=rate, method="cdsp", info={"stage": "hold", "rate": rate},
    )
    return OrientationPrimitive(field, goal, {"hold": True})


