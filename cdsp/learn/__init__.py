"""Learning position primitives: problem building (problem.py), solving (solve.py), fitting (fitting.py)."""

from cdsp.learn.fitting import fit

__all__ = ["fit"]
