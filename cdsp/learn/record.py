"""What a fit records as it runs: the model's info, its progress lines, its clock."""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable
from typing import Any


def reporter(verbose: bool, progress: Callable[[str], None] | None) -> Callable[[str], None]:
    """Where the fit's progress lines go: ``progress`` if given, else stderr when ``verbose``, else nowhere."""

    def report(message: str) -> None:
        if progress is not None:
            progress(f"[cdsp.fit] {message}")
        elif verbose:
            print(f"[cdsp.fit] {message}", file=sys.stderr, flush=True)

    return report


@dataclasses.dataclass(eq=False)
class FitRecord:
    """The running record of one fit.

    Attributes:
        info: the model's info dict, filled in as the fit goes (the fitting functions add the
            outcome: selected candidate, stages, timings).
        log: takes one progress line.
        started: the fit's start on :func:`time.perf_counter`'s clock.
    """

    info: dict[str, Any]
    log: Callable[[str], None]
    started: float

    def elapsed(self) -> float:
        """Seconds since the fit started."""
        return time.perf_counter() - self.started
