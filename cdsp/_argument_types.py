"""Value types of command-line options, shared by ``cdsp``'s subcommands and the benchmark
suites, which build their own parsers (:mod:`cdsp.bench`).

Each takes the option's text and returns its value, or raises
:class:`argparse.ArgumentTypeError`, which argparse reports as a usage error (exit 2).
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from cdsp.methods import NAMES

if TYPE_CHECKING:
    import numpy as np

# numpy is imported where a value needs it: building a parser must not load it (cdsp --help).


def components(text: str) -> int | str | tuple[int, ...]:
    """K, candidates "K1,K2,..." (fit keeps the best), or 'auto' -> "bic" (K by BIC)."""
    if text.strip().lower() in ("auto", "bic"):
        return "bic"
    if "," in text:
        candidates = tuple(positive_int(part) for part in text.split(",") if part.strip())
        if not candidates:
            raise argparse.ArgumentTypeError(f"expected K, K1,K2,... or auto, got {text!r}")
        return candidates
    return positive_int(text)


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def vector(text: str) -> np.ndarray:
    """A point "x1,x2[,x3]": 2 or 3 finite numbers."""
    import numpy as np

    parts = [part for part in text.replace(" ", "").split(",") if part]
    try:
        values = np.array([float(part) for part in parts])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers like 1.5,-2, got {text!r}"
        ) from None
    if values.size not in (2, 3) or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected 2 or 3 finite numbers, got {text!r}")
    return values


def name_list(text: str) -> list[str]:
    """Comma-separated names "A,B", at least one."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return names


def method_list(text: str) -> list[str]:
    """Comma-separated learning methods of :data:`cdsp.methods.NAMES`, without repeats."""
    methods = name_list(text.lower())
    unknown = [method for method in methods if method not in NAMES]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"expected methods from {','.join(NAMES)}, got {','.join(unknown)}"
        )
    return list(dict.fromkeys(methods))
