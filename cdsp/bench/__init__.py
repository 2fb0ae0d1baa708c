"""Benchmarks: the LASA runner and the evaluation and figures it shares with others."""

from cdsp.bench.evaluation import Evaluation, evaluate_primitive
from cdsp.bench.lasa import run_lasa_benchmark

__all__ = ["Evaluation", "evaluate_primitive", "run_lasa_benchmark"]
