"""Pose primitives: a position primitive and an orientation primitive on one clock."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates.product import ProductCertificate
from cdsp.exceptions import ParameterError
from cdsp.primitives.orientation import (
    DEFAULT_TOL,
    OrientationPrimitive,
    tangent_one,
    turn_one,
)
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.rollout import Stepper, check_schedule, run, step_schedule
from cdsp.spaces import quaternion as quat
from cdsp.spaces.euclidean import EuclideanSpace
from cdsp.spaces.unit_quaternion import UnitQuaternionSpace

_POSITIONS = EuclideanSpace(3)
_QUATERNIONS = UnitQuaternionSpace()


@dataclasses.dataclass(frozen=True, eq=False)
class PoseRollout:
    """A reproduction of poses (one start).

    Attributes:
        t: shape (m,) [s], from 0.
        position: shape (m, 3) [data units].
        quaternion: shape (m, 4), unit.
        linear_velocity: shape (m, 3) [data units / s].
        angular_velocity: shape (m, 3), world frame [rad/s].
        goal_position: shape (m, 3), the goal in force at each step.
        goal_quaternion: shape (m, 4).
        converged: both parts are within their tolerances of the final goal.
    """

    t: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    goal_position: np.ndarray
    goal_quaternion: np.ndarray
    converged: bool

    @property
    def final_distance(self) -> float:
        """Distance of the final position to the final goal [data units]."""
        return float(np.linalg.norm(self.position[-1] - self.goal_position[-1]))

    @property
    def final_angle(self) -> float:
        """Angle between the final orientation and the final goal [rad]."""
        return float(quat.distance(self.quaternion[-1], self.goal_quaternion[-1]))


class PosePrimitive:
    """``xdot = f_x(x)`` and ``edot = f_e(e)`` side by side; each contracts to its goal.

    Args:
        position: a 3-D :class:`~cdsp.primitives.position.PositionPrimitive`.
        orientation: an :class:`~cdsp.primitives.orientation.OrientationPrimitive`.
        info: what produced the model.

    Raises:
        ParameterError: parts of another type, or a position part that is not 3-D.
    """

    #: The model-file kind (:mod:`cdsp.io`).
    kind = "pose"

    def __init__(self, position: PositionPrimitive, orientation: OrientationPrimitive, info: Mapping[str, Any] | None = None) -> None:
        if not isinstance(position, PositionPrimitive) or position.dim != 3:
            raise ParameterError(f"a pose primitive needs a 3-D position primitive, got {position!r}")
        if not isinstance(orientation, OrientationPrimitive):
            raise ParameterError(f"expected an OrientationPrimitive, got {type(orientation).__name__}")
        self._position = position
        self._orientation = orientation
        self._info = dict(info or {})

    @property
    def position(self) -> PositionPrimitive:
        """The position primitive."""
        return self._position

    @property
    def orientation(self) -> OrientationPrimitive:
        """The orientation primitive."""
        return self._orientation

    @property
    def goal_position(self) -> np.ndarray:
        """shape (3,)."""
        return self._position.goal

    @property
    def goal_quaternion(self) -> np.ndarray:
        """shape (4,), (w, x, y, z)."""
        return self._orientation.goal

    @property
    def method(self) -> str:
        return self._position.method

    @property
    def certified(self) -> bool:
        """Whether both parts' certificate checks passed."""
        return self._position.certified and self._orientation.certified

    @property
    def certificate(self) -> ProductCertificate | None:
        """Both parts' certificates (None unless both are certified)."""
        position, orientation = self._position.certificate, self._orientation.certificate
        if position is None or orientation is None:
            return None
        return ProductCertificate((("position", position), ("orientation", orientation)))

    @property
    def certified_margin(self) -> float | None:
        """The worse of the two parts' certified margins (negative: both contract); None unless both are certified."""
        certificate = self.certificate
        return None if certificate is None else certificate.margin

    @property
    def info(self) -> dict[str, Any]:
        return dict(self._info)

    def with_goal(self, position: Any | None = None, quaternion: Any | None = None) -> PosePrimitive:
        """The same primitive with a new goal position and/or orientation."""
        moved = self._position if position is None else self._position.with_goal(position)
        turned = self._orientation if quaternion is None else self._orientation.with_goal(quaternion)
        return PosePrimitive(moved, turned, self._info)

    def without_time_law(self) -> PosePrimitive:
        """The same primitive whose parts move at their fields' own speeds."""
        return PosePrimitive(self._position.without_time_law(), self._orientation.without_time_law(), self._info)

    def stepper(self, position0: Any, quaternion0: Any, dt: float, *, duration: float | None = None) -> PoseStepper:
        """This primitive's rollout from a start pose, one step per call: what a robot's control tick runs.

        The :class:`PoseStepper` takes :meth:`rollout`'s steps (both parts on one clock, their
        time laws and couplings included) from the poses it is given, restarted by pushes and
        goal changes as a rollout's events restart it. :meth:`twist` is the untimed field.

        Args:
            position0: shape (3,), where the rollout starts.
            quaternion0: shape (4,), unit.
            dt: step [s] (the control period).
            duration: the time laws' duration [s] (default the demonstrations' mean), as in :meth:`rollout`.

        Raises:
            ParameterError: bad start, ``dt`` or ``duration``.
        """
        schedule = step_schedule(dt, duration)
        moving = Stepper(self._position._track(position0, "position0", schedule, None, None, None))
        turning = Stepper(self._orientation._track(quaternion0, "quaternion0", schedule, DEFAULT_TOL, None, None))
        return PoseStepper(moving, turning)

    def twist(self, position: Any, quaternion: Any) -> tuple[np.ndarray, np.ndarray]:
        """Desired linear and world-frame angular velocity at a pose: the untimed field.

        Both parts' fields themselves, without their time laws (a rollout follows those: see
        :meth:`stepper` for the step a rollout takes from a pose).

        Args:
            position: shape (3,) [data units].
            quaternion: shape (4,), unit (w, x, y, z).

        Returns:
            ``(v (3,) [data units / s], omega (3,) [rad/s])``.
        """
        return self._position.velocity(position), self._orientation.angular_velocity(quaternion)

    def rollout(
        self,
        position0: Any,
        quaternion0: Any,
        dt: float,
        n_steps: int | None = None,
        *,
        until_converged: bool = False,
        tol: float | None = None,
        angle_tol: float = DEFAULT_TOL,
        max_steps: int = 200_000,
        goal_changes: Mapping[int, tuple[Any | None, Any | None]] | None = None,
        pushes: Mapping[int, tuple[Any | None, Any | None]] | None = None,
        duration: float | None = None,
    ) -> PoseRollout:
        """Reproduce from a start pose on one clock.

        Args:
            position0: shape (3,).
            quaternion0: shape (4,).
            dt: step [s].
            n_steps: number of steps; needed unless ``until_converged``.
            until_converged: run until both parts are within their tolerances (both parts
                then have the same length: the one that converged first stays at its goal).
            tol: position tolerance [data units] (default: the position primitive's).
            angle_tol: orientation tolerance [rad].
            max_steps: cap for ``until_converged``.
            goal_changes: {step: (position or None, quaternion or None)}.
            pushes: {step: (displacement or None, world rotation vector or None)}.
            duration: the time laws' duration [s] (default the demonstrations' mean); see
                :meth:`OrientationPrimitive.rollout`.
        """
        position_changes, orientation_changes = split_events(goal_changes, "goal_changes")
        position_pushes, orientation_pushes = split_events(pushes, "pushes")
        schedule = check_schedule(dt, n_steps, until_converged, max_steps, duration)
        moving = self._position._track(position0, "position0", schedule, tol, position_changes, position_pushes)
        turning = self._orientation._track(quaternion0, "quaternion0", schedule, angle_tol, orientation_changes,
                                           orientation_pushes)  # fmt: skip
        run([moving, turning], schedule)  # one clock; each part stops when it converges
        moved, turned = self._position._result(moving), self._orientation._result(turning)
        m = max(len(moved.t), len(turned.t))

        def hold(array: np.ndarray) -> np.ndarray:  # the part that converged first rests at its goal
            return np.concatenate([array, np.repeat(array[-1:], m - len(array), axis=0)])

        x = hold(moved.x)
        position_goal = hold(moved.goal)
        # The velocity at each reproduced state (the field's, times the time law's factor while
        # it runs), with the goal in force at that step; the padded tail rests at the goal.
        v = np.zeros_like(x)
        v[: len(moved.t)] = moved.velocity
        omega = hold(turned.angular_velocity)
        if len(turned.t) < m:
            omega[len(turned.t):] = 0.0
        return PoseRollout(
            t=readonly_copy(dt * np.arange(m)),
            position=readonly_copy(x),
            quaternion=readonly_copy(hold(turned.q)),
            linear_velocity=readonly_copy(v),
            angular_velocity=readonly_copy(omega),
            goal_position=readonly_copy(position_goal),
            goal_quaternion=readonly_copy(hold(turned.goal)),
            converged=bool(moved.converged and turned.converged),
        )

    # --- serialisation ---------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able description; see :func:`cdsp.io.save` (kind ``"pose"``)."""
        from cdsp.io import nested_to_dict, to_jsonable

        return {
            "position": nested_to_dict(self._position),
            "orientation": self._orientation.to_dict(),
            "info": to_jsonable(self._info, "info"),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PosePrimitive:
        """Inverse of :meth:`to_dict` (both parts re-check their certificates)."""
        from cdsp.io import nested_from_dict

        return cls(nested_from_dict(data["position"]), OrientationPrimitive.from_dict(data["orientation"]), data.get("info"))

    def __repr__(self) -> str:
        return f"PosePrimitive(position={self._position!r}, orientation={self._orientation!r})"


class PoseStepper:
    """A pose primitive's rollout taken one step per call from measured poses (:meth:`PosePrimitive.stepper`).

    Both parts are :class:`cdsp.primitives.rollout.Stepper` objects on one clock: each
    :meth:`advance` or :meth:`twist` moves the clock one step, a :meth:`push` restarts both
    parts from the pose given (as a rollout's push of both parts), a :meth:`change_goal` the
    parts whose goal it changes (as a rollout's goal change). Fed its own poses it takes
    :meth:`PosePrimitive.rollout`'s steps.
    """

    def __init__(self, position: Stepper, orientation: Stepper) -> None:
        self._position = position
        self._orientation = orientation
        self._dt = position.dt
        self._turned_to(orientation.goal)

    def _turned_to(self, goal: np.ndarray) -> None:
        """Cache the goal orientation for the scalar conversions of a tick."""
        self._goal_tuple = tuple(float(value) for value in goal)
        self._goal_matrix = quat.to_matrix(goal).tolist()

    @property
    def dt(self) -> float:
        """The step [s]."""
        return self._dt

    @property
    def steps(self) -> int:
        """Steps taken so far."""
        return self._position.steps

    @property
    def timed(self) -> bool:
        """Whether a part follows a time law (while it runs)."""
        return self._position.timed or self._orientation.timed

    @property
    def goal_position(self) -> np.ndarray:
        """shape (3,), the goal in force."""
        return self._position.goal

    @property
    def goal_quaternion(self) -> np.ndarray:
        """shape (4,), the goal orientation in force."""
        return self._orientation.goal

    def _tangent_step(self, quaternion: np.ndarray) -> tuple[tuple[float, ...], np.ndarray]:
        """The tangent at the goal of a quaternion and after the orientation part's step (moves its clock)."""
        e = tangent_one(tuple(float(value) for value in quaternion), self._goal_tuple)
        return e, self._orientation.advance_field(np.array(e))

    def advance(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rollout's next pose from a pose (3,), unit (4,) (unchecked); moves the clock one step."""
        x_next = self._position.advance(position)
        _, e_next = self._tangent_step(quaternion)
        return x_next, _QUATERNIONS.from_tangent(e_next, self.goal_quaternion)

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The world-frame twist ``(v (3,), omega (3,))`` that takes a pose to the rollout's next pose in one step.

        ``v = (x+ - x) / dt`` and ``omega = 2 log(q+ conj(q)) / dt`` (``q+ = exp(omega dt / 2) q``,
        a world-frame rotation), with ``(x+, q+)`` :meth:`advance`'s: moves the clock one step.
        """
        v = (self._position.advance(position) - position) / self._dt
        e, e_next = self._tangent_step(quaternion)
        omega = np.array(turn_one(e, tuple(float(value) for value in e_next), self._goal_matrix)) / self._dt
        return v, omega

    def push(self, position: Any, quaternion: Any) -> None:
        """The pose was pushed to ``(position, quaternion)`` at the current step: both parts go on from there.

        Raises:
            ParameterError: not a finite position (3,) or not a unit quaternion (4,).
        """
        self._position.restart(_POSITIONS.check_goal(position, "pushed position"))
        self._orientation.restart(_QUATERNIONS.check_goal(quaternion, "pushed quaternion"))

    def change_goal(self, position: Any, quaternion: Any, goal_position: Any | None = None,
                    goal_quaternion: Any | None = None) -> None:  # fmt: skip
        """The goal moved at the current step, the pose being ``(position, quaternion)``.

        Each part whose goal is given goes on from the pose towards it (its time law restarts);
        the other part is not touched, as in a rollout's goal change.

        Raises:
            ParameterError: bad poses or goals.
        """
        if goal_position is not None:
            self._position.restart(_POSITIONS.check_goal(position, "position"), _POSITIONS.check_goal(goal_position, "goal position"))
        if goal_quaternion is not None:
            self._orientation.restart(_QUATERNIONS.check_goal(quaternion, "quaternion"),
                                      _QUATERNIONS.check_goal(goal_quaternion, "goal quaternion"))  # fmt: skip
            self._turned_to(self._orientation.goal)


def split_events(events: Mapping[int, tuple[Any | None, Any | None]] | None, name: str) -> tuple[dict[int, Any], dict[int, Any]]:
    """``{step: (position part, orientation part)}`` as one dict per part (a None part is no event).

    Raises:
        ParameterError: an event that is not a pair.
    """
    position: dict[int, Any] = {}
    orientation: dict[int, Any] = {}
    for step, value in (events or {}).items():
        if not (isinstance(value, (tuple, list)) and len(value) == 2):
            raise ParameterError(f"{name}[{step}] must be a pair (position part, orientation part), either may be None")
        for part, event in zip((position, orientation), value, strict=True):
            if event is not None:
                part[step] = event
    return position, orientation
