"""Compiled fields: an export's library behind the interface of the Python fields.

- :class:`CompiledPositionField` (``goal``, ``velocity``, ``field_velocity``, ``jacobian``,
  ``lyapunov``, ``with_goal``; for a ``cdsp-sd`` model also ``in_certified_region``),
  :class:`CompiledOrientationField` (``goal``, ``angular_velocity``, ``tangent_velocity``,
  ``with_goal``) and :class:`CompiledPoseField` (``goal_position``, ``goal_quaternion``,
  ``twist``, ``with_goal``, its ``position`` and ``orientation`` parts): what a controller
  holds. One state costs one C call (:func:`cdsp.export.library.make_caller`), the goal is a
  run-time input (``with_goal`` makes no new code), and they satisfy the robots' field
  protocols (``robots.fields.PositionField``, ``TaskSpaceField``).
- :func:`compiled_primitive`: the Python primitive itself, whose field evaluations (its
  ``velocity``, ``twist`` and every rollout, pushes, goal changes and time laws included) run
  the compiled code instead of NumPy.

These views check shapes, not values: a quaternion must be unit, a state finite.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from cdsp.exceptions import ExportError, ParameterError
from cdsp.export.library import CompiledLibrary
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.primitives.pose import PosePrimitive
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.warped import WarpedPrimitive
from cdsp.spaces.euclidean import EuclideanSpace
from cdsp.spaces.unit_quaternion import UnitQuaternionSpace

_QUATERNIONS = UnitQuaternionSpace()


def _library(value: Any) -> CompiledLibrary:
    if not isinstance(value, CompiledLibrary):
        raise ParameterError(f"expected a cdsp.export.CompiledLibrary, got a {type(value).__name__}")
    return value


def _check_kind(library: CompiledLibrary, kinds: tuple[str, ...], what: str) -> None:
    if library.kind not in kinds:
        raise ExportError(f"a {what} needs an export of a {' or '.join(kinds)} model, got one of a {library.kind} model "
                          f"({library.directory})", path=library.directory)  # fmt: skip


class CompiledPositionField:
    """The compiled field of a position model (or a pose's position part, ``prefix="position_"``).

    Args:
        library: the loaded export.
        goal: the goal [data units] (default the learned one).
        prefix: the functions' prefix inside the library (``""``, or ``"position_"`` in a pose's).
    """

    def __init__(self, library: CompiledLibrary, goal: Any | None = None, *, prefix: str = "") -> None:
        self._library = _library(library)
        self._prefix = prefix
        if not prefix:
            _check_kind(self._library, ("position", "position-sd", "position-warp"), "CompiledPositionField")
        entry = self._library.manifest.entry(f"{prefix}velocity")
        self._chart = EuclideanSpace(entry["inputs"][0]["size"])
        learned = self._library.manifest.constants["goal"]
        self._goal = self._chart.check_goal(learned if goal is None else goal, "goal")
        self._goal.setflags(write=False)
        self._velocity = self._library.caller(f"{prefix}velocity", goal=self._goal)

    @property
    def library(self) -> CompiledLibrary:
        return self._library

    @property
    def goal(self) -> np.ndarray:
        """The goal in force, shape (d,) [data units]."""
        return self._goal

    @property
    def dim(self) -> int:
        return self._chart.dim

    def with_goal(self, goal: Any) -> CompiledPositionField:
        """The same compiled field towards another goal (no new code: the goal is an input)."""
        return type(self)(self._library, goal, prefix=self._prefix)

    def velocity(self, x: Any) -> np.ndarray:
        """f(x) [data units / s] at a state (d,) (one C call) or at states (n, d) (one C loop)."""
        if getattr(x, "ndim", None) == 1 or np.ndim(x) == 1:
            return self._velocity(x)[0]
        return self._library.evaluate(f"{self._prefix}velocity", x, goal=self._goal)[0]

    def field_velocity(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """f translated to ``goal`` at states (n, d), as :meth:`PositionPrimitive.field_velocity`."""
        return self._library.evaluate(f"{self._prefix}velocity", x, goal=goal)[0]

    def jacobian(self, x: Any) -> np.ndarray:
        """df/dx [1/s], shape (d, d) at a state, (n, d, d) at states."""
        return self._library.evaluate(f"{self._prefix}velocity_jacobian", x, goal=self._goal)[0]

    def lyapunov(self, x: Any) -> np.ndarray:
        """``V = (x - goal)^T M (x - goal)`` [data units^2], the certificate's decreasing distance.

        Raises:
            ExportError: an uncertified model (no metric).
        """
        v = self._library.evaluate(f"{self._prefix}lyapunov", x, goal=self._goal)[0]
        return v[..., 0]

    def __repr__(self) -> str:
        return f"CompiledPositionField({self._library.name!r}, goal={self._goal.tolist()})"


class CompiledStateDependentField(CompiledPositionField):
    """:class:`CompiledPositionField` of a ``cdsp-sd`` model, with its certified region."""

    def in_certified_region(self, x: Any) -> np.ndarray | bool:
        """Whether states (d,) or (n, d) lie in the certified region (box and sublevel), moved to the goal."""
        inside = self._library.evaluate(f"{self._prefix}region", x, goal=self._goal)[0][..., 1] > 0.5
        return bool(inside) if np.ndim(inside) == 0 else inside


class CompiledWarpedField(CompiledPositionField):
    """:class:`CompiledPositionField` of a ``cdsp-warp`` model, with its latent coordinates and latent field."""

    def latent_coordinates(self, x: Any) -> np.ndarray:
        """``y = goal + L (phi((x - goal) / L) - phi(0))`` of states (d,) or (n, d)."""
        return self._library.evaluate(f"{self._prefix}latent", x, goal=self._goal)[0]

    def latent_velocity(self, y: Any) -> np.ndarray:
        """The certified latent field ``dy/dt`` [data units / s] at latent coordinates (d,) or (n, d)."""
        return self._library.evaluate(f"{self._prefix}latent_velocity", y, goal=self._goal)[0]

    def state(self, y: Any) -> np.ndarray:
        """The states of latent coordinates (d,) or (n, d): the warp's inverse."""
        return self._library.evaluate(f"{self._prefix}state", y, goal=self._goal)[0]


def position_field(library: CompiledLibrary, goal: Any | None = None, *, prefix: str = "") -> CompiledPositionField:
    """The compiled position field of an export (with ``in_certified_region`` for a cdsp-sd model, the latent
    coordinates of a cdsp-warp one)."""
    names = {entry["name"] for entry in _library(library).manifest.entry_points}
    cls = CompiledStateDependentField if f"{prefix}region" in names else \
        CompiledWarpedField if f"{prefix}latent" in names else CompiledPositionField
    return cls(library, goal, prefix=prefix)


class CompiledOrientationField:
    """The compiled field of an orientation model (or a pose's orientation part, ``prefix="orientation_"``).

    Args:
        library: the loaded export.
        goal: the goal orientation, unit (w, x, y, z) (default the learned one).
        prefix: the functions' prefix inside the library.
    """

    def __init__(self, library: CompiledLibrary, goal: Any | None = None, *, prefix: str = "") -> None:
        self._library = _library(library)
        self._prefix = prefix
        if not prefix:
            _check_kind(self._library, ("orientation",), "CompiledOrientationField")
        learned = self._library.manifest.constants["goal_q"]
        self._goal = _QUATERNIONS.check_goal(learned if goal is None else goal, "goal quaternion")
        self._goal.setflags(write=False)
        self._omega = self._library.caller(f"{prefix}angular_velocity", goal_q=self._goal)

    @property
    def goal(self) -> np.ndarray:
        """The goal orientation in force, (4,) (w, x, y, z)."""
        return self._goal

    def with_goal(self, goal: Any) -> CompiledOrientationField:
        """The same compiled field around another goal orientation (no new code)."""
        return CompiledOrientationField(self._library, goal, prefix=self._prefix)

    def angular_velocity(self, q: Any) -> np.ndarray:
        """World-frame angular velocity [rad/s] at a unit quaternion (4,) (one C call) or at (n, 4)."""
        if getattr(q, "ndim", None) == 1 or np.ndim(q) == 1:
            return self._omega(q)[0]
        return self._library.evaluate(f"{self._prefix}angular_velocity", q, goal_q=self._goal)[0]

    def jacobian(self, q: Any) -> np.ndarray:
        """d omega / d q (the four components independent), (3, 4) or (n, 3, 4)."""
        return self._library.evaluate(f"{self._prefix}angular_velocity_jacobian", q, goal_q=self._goal)[0]

    def tangent_velocity(self, e: Any) -> np.ndarray:
        """The learned field ``edot = f(e)`` [rad/s] on the tangent space at the goal, (3,) or (n, 3)."""
        return self._library.evaluate(f"{self._prefix}tangent_velocity", e)[0]

    def __repr__(self) -> str:
        return f"CompiledOrientationField({self._library.name!r}, goal={self._goal.tolist()})"


class CompiledPoseField:
    """The compiled twist of a pose model: ``(v, omega)`` at a gripper pose in one C call.

    Args:
        library: the loaded export of a pose model.
        goal_position: (3,) [data units] (default the learned one).
        goal_quaternion: (4,) unit (w, x, y, z) (default the learned one).
    """

    def __init__(self, library: CompiledLibrary, goal_position: Any | None = None, goal_quaternion: Any | None = None) -> None:
        self._library = _library(library)
        _check_kind(self._library, ("pose",), "CompiledPoseField")
        self._position = position_field(self._library, goal_position, prefix="position_")
        self._orientation = CompiledOrientationField(self._library, goal_quaternion, prefix="orientation_")
        self._twist = self._library.caller("twist", goal_x=self._position.goal, goal_q=self._orientation.goal)
        # The control tick's call: the caller itself, without the method's frame (0.1 us of the 1 us a call costs).
        self.twist = self._twist

    @property
    def position(self) -> CompiledPositionField:
        """The position part (its region too, for a cdsp-sd position part)."""
        return self._position

    @property
    def orientation(self) -> CompiledOrientationField:
        """The orientation part."""
        return self._orientation

    @property
    def goal_position(self) -> np.ndarray:
        """shape (3,)."""
        return self._position.goal

    @property
    def goal_quaternion(self) -> np.ndarray:
        """shape (4,), (w, x, y, z)."""
        return self._orientation.goal

    def with_goal(self, position: Any | None = None, quaternion: Any | None = None) -> CompiledPoseField:
        """The same compiled field with a new goal position and/or orientation (no new code)."""
        return CompiledPoseField(self._library, self.goal_position if position is None else position,
                                 self.goal_quaternion if quaternion is None else quaternion)  # fmt: skip

    def twist(self, position: Any, quaternion: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(v (3,) [data units / s], omega (3,) [rad/s])`` at a pose, world frame: one C call."""
        v, omega = self._twist(position, quaternion)
        return v, omega

    def jacobian(self, position: Any, quaternion: Any) -> np.ndarray:
        """d (v, omega) / d (x, q), (6, 7)."""
        return self._library.evaluate("twist_jacobian", position, quaternion, goal_x=self.goal_position,
                                      goal_q=self.goal_quaternion)[0]  # fmt: skip

    def __repr__(self) -> str:
        return (f"CompiledPoseField({self._library.name!r}, goal_position={self.goal_position.tolist()}, "
                f"goal_quaternion={self.goal_quaternion.tolist()})")  # fmt: skip


def compiled_field(library: CompiledLibrary) -> CompiledPositionField | CompiledOrientationField | CompiledPoseField:
    """The compiled field of an export, by its kind, towards the learned goal."""
    library = _library(library)
    if library.kind == "pose":
        return CompiledPoseField(library)
    if library.kind == "orientation":
        return CompiledOrientationField(library)
    return position_field(library)


# --- the Python primitive on the compiled field -------------------------------------------


def _compiled_twin(field: PositionPrimitive, library: CompiledLibrary, function: str, takes_goal: bool) -> PositionPrimitive:
    """A copy of ``field`` whose ``field_velocity`` (every evaluation of its field) calls the library.

    One state, shape (1, d), as a rollout step or a control tick asks (the timed tick, several
    times per tick), goes through a :meth:`CompiledLibrary.caller` bound to the goal (kept for
    the last few goals): a microsecond, against ten for :meth:`CompiledLibrary.evaluate`'s
    checks and allocations, which every other call takes.
    """
    callers: dict[bytes, Any] = {}
    one = (1, field.dim)

    def single(x: np.ndarray, goal: np.ndarray | None) -> np.ndarray:
        key = b"" if goal is None else goal.tobytes()
        call = callers.get(key)
        if call is None:
            if len(callers) >= 8:  # goal changes are few: keep the last ones
                callers.pop(next(iter(callers)))
            call = callers[key] = library.caller(function) if goal is None else library.caller(function, goal=goal)
        return call(x[0])[0][None]

    if takes_goal:
        def field_velocity(x: np.ndarray, goal: np.ndarray) -> np.ndarray:
            if type(x) is np.ndarray and x.shape == one and type(goal) is np.ndarray and goal.dtype == np.float64:
                return single(x, goal)
            return library.evaluate(function, x, goal=goal)[0]
    else:  # an orientation's tangent field, whose equilibrium is e = 0 whatever the goal orientation
        def field_velocity(x: np.ndarray, goal: np.ndarray) -> np.ndarray:
            if np.any(goal != 0.0):
                raise ExportError(f"{function} is the field on the tangent space at the goal: its equilibrium is e = 0")
            if type(x) is np.ndarray and x.shape == one:
                return single(x, None)
            return library.evaluate(function, x)[0]

    states = field.goal + field.length_scale * np.vstack([np.zeros(field.dim), np.eye(field.dim), -0.5 * np.eye(field.dim)])
    expected, found = field.field_velocity(states, field.goal), field_velocity(states, field.goal)
    scale = max(float(np.abs(expected).max()), 1e-300)
    if not float(np.abs(found - expected).max()) <= 1e-9 * scale:
        raise ExportError(f"the library {library.name!r} ({library.directory}) computes another field than this "
                          f"primitive's: it was exported from another model", path=library.directory)  # fmt: skip
    twin = copy.copy(field)
    twin.field_velocity = field_velocity  # the instance's evaluation, shadowing the class's
    return twin


def compiled_primitive(library: CompiledLibrary, primitive: Any | None = None) -> Any:
    """The primitive whose field evaluations run the compiled code (``velocity``, ``twist``, ``rollout``).

    Everything else is the Python primitive's: the rollout loop, its checks, events and time
    law (:mod:`cdsp.primitives.rollout`), so a rollout gives the Python rollout's result to
    rounding. Goal changes need no new code.

    Args:
        library: the loaded export.
        primitive: the exported primitive, possibly moved to another goal or given another
            time law; default the export's model file.

    Raises:
        ExportError: the library is of another kind, or computes another field than ``primitive``.
    """
    library = _library(library)
    primitive = library.primitive if primitive is None else primitive
    kind = library.kind
    if isinstance(primitive, PosePrimitive) and kind == "pose":
        position = _compiled_twin(primitive.position, library, "position_velocity", True)
        part = primitive.orientation
        field = _compiled_twin(part.field, library, "orientation_tangent_velocity", False)
        turning = OrientationPrimitive(field, part.goal, part.info, part.time_law)
        return PosePrimitive(position, turning, primitive.info)
    if isinstance(primitive, OrientationPrimitive) and kind == "orientation":
        field = _compiled_twin(primitive.field, library, "tangent_velocity", False)
        return OrientationPrimitive(field, primitive.goal, primitive.info, primitive.time_law)
    if isinstance(primitive, WarpedPrimitive) and kind == primitive.kind:
        # the latent field (what rollouts integrate) and the field in x run in C; the chart (phi, phi^-1) in Python
        twin = copy.copy(primitive)
        twin._latent = _compiled_twin(primitive.latent, library, "latent_velocity", True)

        def velocity(x: np.ndarray, goal: np.ndarray) -> np.ndarray:
            return library.evaluate("velocity", x, goal=goal)[0]

        twin._velocity = velocity  # the instance's J_phi^-1 f(y), shadowing the class's
        return twin
    if isinstance(primitive, PositionPrimitive) and kind == primitive.kind:
        return _compiled_twin(primitive, library, "velocity", True)
    raise ExportError(f"the library {library.name!r} is the export of a {kind} model, not of a "
                      f"{getattr(primitive, 'kind', type(primitive).__name__)} primitive", path=library.directory)  # fmt: skip
