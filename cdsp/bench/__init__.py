"""Benchmarks: the LASA runner and the evaluation and figures it shares with others.

Each suite (``lasa``, ``orientation``, ``robottasks``, ``intent``) owns its command-line options
(``register``); their packages (the Cartesian DMP peer, DTW, figures, progress bars) are cdsp's
``bench`` extra.
"""

from cdsp._extras import require_extra

# Checked before any benchmark code runs (without importing the packages), so that a long run
# cannot stop half-way on a missing one.
require_extra("bench", "cdsp.bench (the benchmarks)")

from cdsp.bench.evaluation import Evaluation, evaluate_primitive  # noqa: E402 (after the check)
from cdsp.bench.lasa import run_lasa_benchmark  # noqa: E402

__all__ = ["Evaluation", "evaluate_primitive", "run_lasa_benchmark"]
