"""Time laws on primitives: the one place a primitive takes, checks and drops its time law.

A time law (:mod:`cdsp.timing.time_law`) runs on a field certified with a constant metric;
:class:`TimeLawHolder` gives a primitive ``time_law``, ``with_time_law`` and
``without_time_law`` around the field it times.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, Any, Self

from cdsp.certificates.time_law_check import check_time_law
from cdsp.exceptions import ParameterError
from cdsp.timing.time_law import TimeLaw, constant_metric

if TYPE_CHECKING:
    from cdsp.primitives.position import PositionPrimitive

def checked_time_law(time_law: Any, field: PositionPrimitive) -> TimeLaw | None:
    """``time_law`` if it can run on ``field`` (a TimeLaw, a constant-metric field), or None.

    Raises:
        ParameterError: not a :class:`~cdsp.timing.time_law.TimeLaw`, a field without a constant
            metric, or a law whose duration or nominal starts do not fit the field
            (:func:`cdsp.certificates.time_law_check.check_time_law`).
    """
    if time_law is None:
        return None
    if not isinstance(time_law, TimeLaw):
        raise ParameterError(f"time_law must be a cdsp.timing.time_law.TimeLaw, got {type(time_law).__name__}")
    constant_metric(field)  # refuses a field without a constant metric
    check_time_law(time_law, dim=field.dim, length_scale=field.length_scale, time_scale=field.time_scale)
    return time_law


class TimeLawHolder(abc.ABC):
    """A primitive whose rollouts may follow a time law on one field.

    Subclasses set ``_time_law`` (checked with :func:`checked_time_law`) and provide
    :meth:`_timed_field` and :meth:`_with_checked_time_law`.
    """

    _time_law: TimeLaw | None

    @property
    def time_law(self) -> TimeLaw | None:
        """The timing rollouts follow (None: the field's own speed)."""
        return self._time_law

    def with_time_law(self, time_law: TimeLaw | None) -> Self:
        """The same primitive whose rollouts follow ``time_law`` (None: the field's own speed).

        Raises:
            ParameterError: the law cannot run on this primitive's field (:func:`checked_time_law`).
        """
        if time_law is self._time_law:
            return self
        return self._with_checked_time_law(checked_time_law(time_law, self._timed_field()))

    def without_time_law(self) -> Self:
        """The same primitive whose rollouts move at the field's own speed."""
        return self.with_time_law(None)

    @abc.abstractmethod
    def _timed_field(self) -> PositionPrimitive:
        """The field the law times."""

    @abc.abstractmethod
    def _with_checked_time_law(self, time_law: TimeLaw | None) -> Self:
        """A copy with ``time_law``, already checked against the field."""
