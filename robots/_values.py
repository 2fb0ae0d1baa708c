"""Turning user-given values into numbers, with a ParameterError (not numpy's ValueError) when they are not."""

from __future__ import annotations

from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError


def float_array(value: Any, name: str) -> np.ndarray:
    """``value`` as a float64 array; a ParameterError naming ``name`` when it holds no numbers."""
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be numbers, got {value!r} ({exc})") from None


def finite_float(value: Any, name: str) -> float:
    """``value`` as one finite float; a ParameterError naming ``name`` otherwise."""
    out = float_array(value, name)
    if out.shape != () or not np.isfinite(out):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    return float(out)
