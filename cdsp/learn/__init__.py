"""Learning position primitives: problem building (problem.py), solving (solve.py), fitting (fit.py)."""

from cdsp.learn.fit import fit

__all__ = ["fit"]
