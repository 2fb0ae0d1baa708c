"""A declared uniform clock, for recordings that store no timestamps."""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp.exceptions import ParameterError


@dataclasses.dataclass(frozen=True)
class UniformClock:
    """Evenly spaced sample times starting at 0, given by a rate or by a total duration.

    Exactly one of the two is set. ``UniformClock(duration_s=10.0)`` spreads n samples over
    10 s (step ``10 / (n - 1)``); ``UniformClock(rate_hz=100.0)`` steps by 0.01 s.

    Attributes:
        rate_hz: samples per second [Hz].
        duration_s: time from the first to the last sample [s].
    """

    rate_hz: float | None = None
    duration_s: float | None = None

    def __post_init__(self) -> None:
        given = [v for v in (self.rate_hz, self.duration_s) if v is not None]
        if len(given) != 1:
            raise ParameterError("declare a clock by exactly one of rate_hz and duration_s")
        if not (np.isfinite(given[0]) and given[0] > 0):
            raise ParameterError(f"a clock's rate or duration must be a positive number, got {given[0]}")

    def times(self, n_samples: int) -> np.ndarray:
        """Sample times, shape (n_samples,) [s]."""
        if self.rate_hz is not None:
            return np.arange(n_samples) / self.rate_hz
        return np.linspace(0.0, self.duration_s, n_samples)

    def describe(self) -> str:
        """For reports: ``"declared clock 100 Hz"`` or ``"declared clock 10 s per recording"``."""
        if self.rate_hz is not None:
            return f"declared clock {self.rate_hz:g} Hz"
        return f"declared clock {self.duration_s:g} s per recording"
