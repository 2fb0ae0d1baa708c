"""What every primitive is: a certified (or not) field towards a goal, reproduced by one loop.

:class:`PositionPrimitive`, :class:`StateDependentPrimitive`, :class:`OrientationPrimitive` and
:class:`PosePrimitive` all satisfy :class:`Primitive`; the two that time one field with a time
law also satisfy :class:`TimedPrimitive`. The velocity at a state is named by the state space:
``velocity(x)`` for positions, ``angular_velocity(q)`` for orientations, ``twist(x, q)`` for
poses; a rollout's arguments likewise (:mod:`cdsp.primitives.rollout` runs them all).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from cdsp.certificates.checker import Certificate
    from cdsp.timing.time_law import TimeLaw


@runtime_checkable
class Primitive(Protocol):
    """A learned movement primitive.

    Attributes:
        kind: the model-file kind (:mod:`cdsp.io`): ``"position"``, ``"position-sd"``,
            ``"orientation"`` or ``"pose"``.
    """

    kind: str

    @property
    def method(self) -> str:
        """The learning method (:mod:`cdsp.methods`)."""
        ...

    @property
    def certified(self) -> bool:
        """Whether the certificate check passed (:mod:`cdsp.certificates.checker`)."""
        ...

    @property
    def certificate(self) -> Certificate | None:
        """What the check verified; None without a certificate."""
        ...

    @property
    def certified_margin(self) -> float | None:
        """The largest eigenvalue of the verified condition (negative: contracting); None without a certificate."""
        ...

    @property
    def info(self) -> dict[str, Any]:
        """What produced the model."""
        ...

    def with_goal(self, goal: Any, /) -> Primitive:
        """The same primitive towards a new goal (the certificate is kept)."""
        ...

    def without_time_law(self) -> Primitive:
        """The same primitive moving at its fields' own speeds."""
        ...

    def rollout(self, *args: Any, **kwargs: Any) -> Any:
        """A reproduction by explicit Euler with pushes, goal changes and the time law (:mod:`cdsp.primitives.rollout`)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description (:func:`cdsp.io.save`)."""
        ...


@runtime_checkable
class TimedPrimitive(Primitive, Protocol):
    """A primitive on one field, whose rollouts may follow a time law (:mod:`cdsp.primitives.timed`)."""

    @property
    def goal(self) -> np.ndarray:
        """The goal state."""
        ...

    @property
    def time_law(self) -> TimeLaw | None:
        """The timing rollouts follow (None: the field's own speed)."""
        ...

    def with_time_law(self, time_law: TimeLaw | None) -> TimedPrimitive:
        """The same primitive whose rollouts follow ``time_law``."""
        ...
