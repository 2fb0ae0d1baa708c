"""Array helpers shared by the value types."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def readonly_copy(array: Any) -> np.ndarray:
    """A float64 copy that cannot be written to (stored state is never aliased or mutated)."""
    out = np.array(array, dtype=np.float64)
    out.setflags(write=False)
    return out


def map_rows_of_each(function: Callable[[np.ndarray], np.ndarray], arrays: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``[function(a) for a in arrays]`` by one call on their rows stacked, for a row-wise ``function``.

    A map whose NumPy operations cost per call as much as per row (a warp's inverse on a
    demonstration's 1000 states) runs once instead of once per array.
    """
    if not len(arrays):
        return []
    stacked = function(np.concatenate(arrays))
    return np.split(stacked, np.cumsum([len(a) for a in arrays])[:-1])

