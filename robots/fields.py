"""Task-space velocity fields: what the controller asks of the gripper at each pose.

The playback loop (:mod:`robots.playback`) needs one thing from a movement primitive: a
*task-space velocity field*, ``twist(position, quaternion) -> (v, omega)`` in the world frame,
with its goal pose and a way to move that goal (:class:`TaskSpaceField`). cdsp's
``PosePrimitive`` (position and orientation primitives side by side) is such a field as it
is. The adapters here make one from a *position* field when the orientation is not learned:

- :class:`PlanarField` puts a 2-D position primitive (LASA handwriting) on a plane in the
  world, scaled to metres, with a proportional term that keeps the gripper on the plane.
- :class:`HeldOrientation` adds a proportional orientation term that holds a fixed
  orientation (the pen of the draw demo), ``omega = -k * 2 log(q * conj(q_goal))``.

Both proportional terms are exponentially stable and decoupled from the learned part, so
the composite field keeps the learned primitive's convergence to the goal.

**One primitive, one clock.** ``twist`` is the untimed field. What a primitive's rollout does
(its time law, its coupling, its Euler sub-steps) needs a clock: :func:`tick_stepper` gives the
:class:`TickStepper` the control tick runs, one rollout step per tick from the measured pose,
restarted by pushes and goal changes as a rollout's events restart it. cdsp's
``PosePrimitive.stepper`` is one; the adapters here make one from their learned part's
``stepper`` (the proportional terms need no clock). A field without a stepper (the
:class:`PointAttractor`, a compiled field, a ``cdsp-warp`` primitive) plays its twist.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.spaces import quaternion as quat
from robots._values import float_array


@runtime_checkable
class TaskSpaceField(Protocol):
    """A task-space velocity field with a goal pose (cdsp's ``PosePrimitive`` is one).

    ``twist`` returns the world-frame linear velocity (3,) [m/s] and angular velocity (3,)
    [rad/s] wanted at a gripper pose (position (3,) [m], unit quaternion (4,) wxyz).
    """

    @property
    def goal_position(self) -> np.ndarray: ...

    @property
    def goal_quaternion(self) -> np.ndarray: ...

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def with_goal(self, position: Any | None = None, quaternion: Any | None = None) -> TaskSpaceField: ...


class TickStepper(Protocol):
    """A primitive's rollout taken one step per control tick (cdsp's ``PoseStepper`` is one).

    ``twist`` is the world-frame twist that takes the measured pose to the rollout's next pose
    in one tick (and moves the clock one step); ``push`` and ``change_goal`` are a push and a
    goal change at the current step, as a rollout applies them.
    """

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def push(self, position: Any, quaternion: Any) -> None: ...

    def change_goal(self, position: Any, quaternion: Any, goal_position: Any | None = None,
                    goal_quaternion: Any | None = None) -> None: ...  # fmt: skip


class PositionStepper(Protocol):
    """A position primitive's rollout one step per call (:class:`cdsp.primitives.rollout.Stepper`)."""

    def advance(self, state: np.ndarray) -> np.ndarray: ...

    def restart(self, state: np.ndarray, goal: np.ndarray | None = None) -> None: ...


def tick_stepper(field: Any, position: Any, quaternion: Any, dt: float) -> TickStepper | None:
    """The rollout the control tick runs for ``field`` from a start pose, one step of ``dt`` [s] per tick.

    None when the field has no rollout clock (its ``twist`` is all it has: the
    :class:`PointAttractor`, a compiled field, a ``cdsp-warp`` or gmr position part).
    """
    make = getattr(field, "stepper", None)
    return None if make is None else make(position, quaternion, dt)


@runtime_checkable
class PositionField(Protocol):
    """A position velocity field ``xdot = f(x)`` with a goal (cdsp's ``PositionPrimitive`` is one)."""

    @property
    def goal(self) -> np.ndarray: ...

    def velocity(self, x: Any) -> np.ndarray: ...

    def with_goal(self, goal: np.ndarray) -> PositionField: ...


def _vector(value: Any, size: int, name: str) -> np.ndarray:
    out = float_array(value, name)
    if out.shape != (size,) or not np.all(np.isfinite(out)):
        raise ParameterError(f"{name} must be a finite vector of shape ({size},), got shape {out.shape}")
    return out


class PlanarField:
    """A 2-D position primitive drawn on a plane in the world, in metres.

    .. math::
        u = A^T (p - o) / s, \\qquad
        \\dot p = s A f(u) - k_n\\, n\\, n^T (p - o)

    with ``o`` the plane's origin, ``A`` (3, 2) its orthonormal in-plane axes, ``n`` their
    normal, ``s`` metres per data unit and ``k_n`` the (proportional) gain that pulls the
    gripper back onto the plane.

    Args:
        primitive: a 2-D position field in data units (e.g. a LASA primitive, mm).
        origin: shape (3,) [m], where the data origin lands on the plane.
        axes: shape (3, 2), orthonormal columns: the world directions of the data's x and y.
        scale: metres per data unit (1e-3 for mm at life size).
        normal_gain: [1/s], rate at which an offset from the plane decays.
    """

    def __init__(self, primitive: PositionField, origin: Any, axes: Any, *, scale: float = 1e-3, normal_gain: float = 4.0) -> None:
        if np.shape(primitive.goal) != (2,):
            raise ParameterError(f"PlanarField needs a 2-D position field, got a goal of shape {np.shape(primitive.goal)}")
        axes = np.array(axes, dtype=np.float64)
        if axes.shape != (3, 2) or not np.allclose(axes.T @ axes, np.eye(2), atol=1e-9):
            raise ParameterError(f"axes must be a (3, 2) matrix with orthonormal columns, got {axes.shape}")
        if not (np.isfinite(scale) and scale > 0) or not (np.isfinite(normal_gain) and normal_gain > 0):
            raise ParameterError(f"scale and normal_gain must be positive, got {scale}, {normal_gain}")
        self._primitive = primitive
        self._origin = _vector(origin, 3, "origin")
        self._axes = axes
        self._normal = np.cross(axes[:, 0], axes[:, 1])
        self._scale = float(scale)
        self._normal_gain = float(normal_gain)

    @property
    def primitive(self) -> PositionField:
        """The 2-D field in data units."""
        return self._primitive

    @property
    def origin(self) -> np.ndarray:
        """shape (3,) [m]."""
        return self._origin.copy()

    @property
    def axes(self) -> np.ndarray:
        """shape (3, 2)."""
        return self._axes.copy()

    @property
    def scale(self) -> float:
        """Metres per data unit."""
        return self._scale

    @property
    def goal(self) -> np.ndarray:
        """shape (3,) [m], on the plane."""
        return self.to_world(self._primitive.goal)

    def to_world(self, u: Any) -> np.ndarray:
        """Plane coordinates (..., 2) [data units] -> world points (..., 3) [m]."""
        return self._origin + self._scale * np.asarray(u, dtype=np.float64) @ self._axes.T

    def to_plane(self, p: Any) -> np.ndarray:
        """World points (..., 3) [m] -> plane coordinates (..., 2) [data units]."""
        return (np.asarray(p, dtype=np.float64) - self._origin) @ self._axes / self._scale

    def velocity(self, x: Any) -> np.ndarray:
        """The velocity (3,) [m/s] at a world point (3,) [m]."""
        offset = np.asarray(x, dtype=np.float64) - self._origin
        u = offset @ self._axes / self._scale
        v = self._scale * self._axes @ self._primitive.velocity(u)
        return v - self._normal_gain * self._normal * (self._normal @ offset)

    def stepper(self, x0: Any, dt: float) -> PlanarStepper | None:
        """The drawing's rollout from ``x0`` (3,) [m], one step of ``dt`` [s] per call (None: the 2-D part has none).

        The 2-D primitive's own stepper in plane coordinates (its time law and sub-steps), the
        normal pull as in :meth:`velocity` (one Euler step).
        """
        make = getattr(self._primitive, "stepper", None)
        return None if make is None else PlanarStepper(self, make(self.to_plane(_vector(x0, 3, "x0")), dt), dt)

    def with_goal(self, goal: Any) -> PlanarField:
        """The same drawing with its goal moved to ``goal`` (3,) [m].

        The plane is shifted along its normal to pass through the new goal, and the 2-D field
        is translated to the goal's in-plane coordinates (no re-planning).
        """
        offset = _vector(goal, 3, "goal") - self._origin
        origin = self._origin + self._normal * (self._normal @ offset)
        moved = PlanarField(self._primitive, origin, self._axes, scale=self._scale, normal_gain=self._normal_gain)
        return PlanarField(
            self._primitive.with_goal(moved.to_plane(goal)), origin, self._axes, scale=self._scale, normal_gain=self._normal_gain
        )


class PlanarStepper:
    """A :class:`PlanarField`'s rollout one step per call: the 2-D primitive's stepper on the plane.

    ``advance(x) = x + s A (u+ - u) - dt k_n n n^T (x - o)`` with ``u = A^T (x - o) / s`` and
    ``u+`` the 2-D stepper's next state; a goal change moves the plane as :meth:`PlanarField.with_goal`.
    """

    def __init__(self, plane: PlanarField, inner: PositionStepper, dt: float) -> None:
        self._plane, self._inner, self._dt = plane, inner, float(dt)

    @property
    def goal(self) -> np.ndarray:
        """shape (3,) [m], the goal in force."""
        return self._plane.goal

    def advance(self, x: np.ndarray) -> np.ndarray:
        """The position (3,) [m] one step later from ``x`` (3,); moves the clock one step."""
        plane = self._plane
        offset = np.asarray(x, dtype=np.float64) - plane._origin
        u = offset @ plane._axes / plane._scale
        u_next = self._inner.advance(u)
        normal = plane._normal
        return x + plane._scale * plane._axes @ (u_next - u) - self._dt * plane._normal_gain * normal * (normal @ offset)

    def restart(self, x: np.ndarray, goal: np.ndarray | None = None) -> None:
        """A push (the gripper at ``x``) or a goal change (``goal`` (3,) [m]) at the current step."""
        if goal is None:
            self._inner.restart(self._plane.to_plane(x))
            return
        self._plane = self._plane.with_goal(goal)
        self._inner.restart(self._plane.to_plane(x), self._plane.primitive.goal)


class HeldOrientation:
    """A position field plus a proportional term that holds one orientation.

    .. math::
        v = f(p), \\qquad \\omega = -k\\, 2 \\log(q \\otimes \\bar q^*)

    (world frame). Along ``qdot = 0.5 (0, omega) q`` the rotation error's angle decays as
    ``exp(-k t)``: a proportional controller, not a learned primitive. Used where the task
    does not need a demonstrated orientation (a pen kept vertical).

    Args:
        position_field: a 3-D position field in metres (a :class:`PlanarField`, or a 3-D
            ``PositionPrimitive`` trained in metres).
        quaternion: shape (4,) wxyz, the orientation to hold.
        gain: k [1/s].
    """

    def __init__(self, position_field: PositionField, quaternion: Any, *, gain: float = 3.0) -> None:
        if np.shape(position_field.goal) != (3,):
            raise ParameterError(f"HeldOrientation needs a 3-D position field, got a goal of shape {np.shape(position_field.goal)}")
        if not (np.isfinite(gain) and gain > 0):
            raise ParameterError(f"gain must be a positive rate [1/s], got {gain}")
        self._position_field = position_field
        self._quaternion = quat.check_unit(quaternion, "held quaternion")
        self._gain = float(gain)

    @property
    def position_field(self) -> PositionField:
        """The position part."""
        return self._position_field

    @property
    def gain(self) -> float:
        """The orientation gain k [1/s]."""
        return self._gain

    @property
    def goal_position(self) -> np.ndarray:
        """shape (3,) [m]."""
        return np.asarray(self._position_field.goal, dtype=np.float64).copy()

    @property
    def goal_quaternion(self) -> np.ndarray:
        """shape (4,) wxyz."""
        return self._quaternion.copy()

    def angular_velocity(self, quaternion: np.ndarray) -> np.ndarray:
        """``omega (3,) [rad/s]``, world frame: the proportional term towards the held orientation."""
        error = quat.to_rotation_vector(quat.multiply(quaternion, quat.conjugate(self._quaternion)))
        return -self._gain * error

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v (3,) [m/s], omega (3,) [rad/s])`` at a gripper pose, world frame (the untimed field)."""
        return self._position_field.velocity(position), self.angular_velocity(quaternion)

    def stepper(self, position: Any, quaternion: Any, dt: float) -> HeldStepper | None:
        """The rollout the control tick runs (:class:`HeldStepper`); None when the position part has no stepper."""
        make = getattr(self._position_field, "stepper", None)
        return None if make is None else HeldStepper(make(position, dt), self, dt)

    def with_goal(self, position: Any | None = None, quaternion: Any | None = None) -> HeldOrientation:
        """The same field with a new goal position and/or held orientation."""
        field = self._position_field if position is None else self._position_field.with_goal(_vector(position, 3, "goal position"))
        held = self._quaternion if quaternion is None else quaternion
        return HeldOrientation(field, held, gain=self._gain)


class HeldStepper:
    """A :class:`HeldOrientation`'s tick: its position part's rollout step, the held orientation's proportional term.

    ``v = (x+ - x) / dt`` with ``x+`` the position stepper's next state; ``omega`` is
    :meth:`HeldOrientation.angular_velocity` (a proportional term has no clock).
    """

    def __init__(self, position: PositionStepper, held: HeldOrientation, dt: float) -> None:
        self._position, self._held, self._dt = position, held, float(dt)

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tick's twist ``(v (3,) [m/s], omega (3,) [rad/s])``; moves the clock one step."""
        return (self._position.advance(position) - position) / self._dt, self._held.angular_velocity(quaternion)

    def push(self, position: Any, quaternion: Any) -> None:
        """The gripper was pushed to ``position`` at the current step."""
        self._position.restart(_vector(position, 3, "pushed position"))

    def change_goal(self, position: Any, quaternion: Any, goal_position: Any | None = None,
                    goal_quaternion: Any | None = None) -> None:  # fmt: skip
        """The goal moved at the current step (position part restarted when ``goal_position`` is given)."""
        if goal_position is not None:
            self._position.restart(_vector(position, 3, "position"), _vector(goal_position, 3, "goal position"))
        if goal_quaternion is not None:
            self._held = self._held.with_goal(quaternion=goal_quaternion)


class PointAttractor:
    """A proportional point-to-point field with a speed cap: how the arm moves to a start pose.

    .. math::
        v = -k (p - p^*) \\min(1, v_{max} / (k |p - p^*|)), \\qquad
        \\omega = -k\\, 2 \\log(q \\otimes \\bar q^*) \\min(1, \\omega_{max} / (k\\, |2 \\log(\\cdot)|))

    Not a learned primitive: it carries the gripper to where a reproduction starts (the
    demos' "pen up" move). Straight lines at a capped speed, exponential at the end.

    Args:
        position: shape (3,) [m].
        quaternion: shape (4,) wxyz.
        gain: k [1/s].
        max_speed: [m/s].
        max_angular_speed: [rad/s].
    """

    def __init__(self, position: Any, quaternion: Any, *, gain: float = 2.0, max_speed: float = 0.25, max_angular_speed: float = 1.0) -> None:
        for name, value in (("gain", gain), ("max_speed", max_speed), ("max_angular_speed", max_angular_speed)):
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be positive, got {value}")
        self._position = _vector(position, 3, "position")
        self._quaternion = quat.check_unit(quaternion, "quaternion")
        self._gain, self._max_speed, self._max_angular = float(gain), float(max_speed), float(max_angular_speed)

    @property
    def goal_position(self) -> np.ndarray:
        """shape (3,) [m]."""
        return self._position.copy()

    @property
    def goal_quaternion(self) -> np.ndarray:
        """shape (4,) wxyz."""
        return self._quaternion.copy()

    @staticmethod
    def _capped(error: np.ndarray, gain: float, cap: float) -> np.ndarray:
        norm = float(np.linalg.norm(error))
        return -gain * error * (1.0 if gain * norm <= cap else cap / (gain * norm))

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v (3,) [m/s], omega (3,) [rad/s])`` at a gripper pose, world frame."""
        rotation_error = quat.to_rotation_vector(quat.multiply(quaternion, quat.conjugate(self._quaternion)))
        return (
            self._capped(np.asarray(position) - self._position, self._gain, self._max_speed),
            self._capped(rotation_error, self._gain, self._max_angular),
        )

    def with_goal(self, position: Any | None = None, quaternion: Any | None = None) -> PointAttractor:
        """The same field towards a new pose."""
        return PointAttractor(
            self._position if position is None else position,
            self._quaternion if quaternion is None else quaternion,
            gain=self._gain, max_speed=self._max_speed, max_angular_speed=self._max_angular,
        )  # fmt: skip


def certified_region_mask(field: Any, positions: Any) -> np.ndarray | None:
    """Which gripper positions (n, 3) [m] lie in the certified region of ``field``'s learned position part.

    A ``cdsp-sd`` primitive is certified on a region only (``in_certified_region``); outside
    it the field has no guarantee. The adapters here map the gripper position into the
    primitive's coordinates (a :class:`PlanarField`'s plane). Returns None when the position
    part has no region: a constant-metric certificate holds everywhere, and the proportional
    terms are stable everywhere.
    """
    positions = np.atleast_2d(np.asarray(positions, dtype=np.float64))
    if isinstance(field, HeldOrientation):
        return certified_region_mask(field.position_field, positions)
    placement = getattr(field, "placement", None)  # a robots.placement.PlacedField: the model in recorded units
    if placement is not None and hasattr(field, "field"):
        return certified_region_mask(field.field, placement.invert_position(positions))
    if isinstance(field, PlanarField):
        inner = field.primitive
        if not hasattr(inner, "in_certified_region"):
            return None
        return np.asarray(inner.in_certified_region(field.to_plane(positions)), dtype=bool)
    part = getattr(field, "position", None)  # cdsp's PosePrimitive: its position primitive
    if hasattr(part, "in_certified_region"):
        return np.asarray(part.in_certified_region(positions), dtype=bool)
    if hasattr(field, "in_certified_region"):
        return np.asarray(field.in_certified_region(positions), dtype=bool)
    return None


def not_a_task_space_field(field: Any) -> str:
    """Why ``field`` cannot be played on the arm, and what to do instead (for a ParameterError)."""
    goal = getattr(field, "goal", None)
    if goal is not None and callable(getattr(field, "velocity", None)):
        what = f"a {np.size(goal)}-D position field ({type(field).__name__})"
    else:
        what = f"a {type(field).__name__}"
    return (
        f"the robot plays a task-space field with a goal pose (a 3-D position model in metres with an "
        f"orientation, or a pose model), got {what}. Fit a pose model (cdsp.fit_pose), wrap a 3-D position "
        "model in metres in robots.fields.HeldOrientation(model, quaternion), or put a 2-D model on a plane "
        "with HeldOrientation(PlanarField(model, origin, axes, scale=...), quaternion)"
    )
