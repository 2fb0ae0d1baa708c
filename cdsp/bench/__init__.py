"""Benchmarks: the LASA runner and the evaluation and figures it shares with others.

Each suite (``lasa``, ``orientation``, ``robottasks``, ``intent``) owns its command-line options
(``register``); their packages (the Cartesian DMP peer, DTW, figures, progress bars) are cdsp's
``bench`` extra.
"""

from cdsp._extras import require_extra

# Checked before any benchmark code runs (without importing the packages), so that a long run
# cannot stop half-way on a missing one.
require_extra("bench", "cdsp.bench (the benchmarks)")

import importlib as _importlib
from typing import TYPE_CHECKING as _TYPE_CHECKING

# Names -> defining module, imported on first use, so that building the command line's parser
# (each suite's ``register``) does not load the benchmarks' packages.
_EXPORTS = {"Evaluation": "cdsp.bench.evaluation", "evaluate_primitive": "cdsp.bench.evaluation",
            "run_lasa_benchmark": "cdsp.bench.lasa"}  # fmt: skip

if _TYPE_CHECKING:
    from cdsp.bench.evaluation import Evaluation, evaluate_primitive
    from cdsp.bench.lasa import run_lasa_benchmark


def __getattr__(name: str) -> object:
    if name in _EXPORTS:
        value = getattr(_importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cdsp.bench' has no attribute {name!r}")


__all__ = ["Evaluation", "evaluate_primitive", "run_lasa_benchmark"]
