"""Whether a time law fits the field it times: its duration and nominal starts against the field.

The law's own bounds (rho, level, gain, coupling) are checked by
:class:`~cdsp.timing.time_law.TimeLaw`; a law runs only on a constant-metric certificate
(:func:`cdsp.primitives.timed.checked_time_law`).
"""

from __future__ import annotations

import numpy as np

from cdsp.certificates.numbers import REVERIFY_TOL
from cdsp.exceptions import ParameterError
from cdsp.timing.time_law import TimeLaw

#: A time law's duration must lie within these multiples of the field's time scale T.
DURATION_LIMITS = (1e-3, 1e3)


def check_time_law(law: TimeLaw, *, dim: int, length_scale: float, time_scale: float) -> None:
    """A time law on a field of dimension ``dim`` and scales L, T: its duration and nominal starts.

    Raises:
        ParameterError: a duration outside :data:`DURATION_LIMITS` times T, nominal starts of
            another dimension or farther than L from the goal.
    """
    low, high = DURATION_LIMITS
    ratio = law.duration / time_scale
    if not (low <= ratio <= high):
        raise ParameterError(f"the time law's duration {law.duration:.4g} s is {ratio:.3g} times the field's time scale "
                             f"{time_scale:.4g} s; a law must last {low:g} to {high:g} times it")  # fmt: skip
    starts = law.nominal_starts
    if starts is not None:
        if starts.shape[1] != dim:
            raise ParameterError(f"the time law's nominal starts have dimension {starts.shape[1]}, the field {dim}")
        with np.errstate(over="ignore"):  # an absurd start overflows to inf, which is refused below
            farthest = float(np.linalg.norm(starts, axis=1).max())
        if farthest > length_scale * (1.0 + REVERIFY_TOL):
            raise ParameterError(f"the time law's nominal starts lie up to {farthest:.4g} from the goal, beyond the "
                                 f"field's length scale {length_scale:.4g} (the demonstrations' farthest sample)")
