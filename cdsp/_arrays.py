"""Array helpers shared by the value types."""

from __future__ import annotations

from typing import Any

import numpy as np


def readonly_copy(array: Any) -> np.ndarray:
    """A float64 copy that cannot be written to (stored state is never aliased or mutated)."""
    out = np.array(array, dtype=np.float64)
    out.setflags(write=False)
    return out
