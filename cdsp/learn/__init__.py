"""All learning: :func:`fit` (position primitives), orientation and pose fits, time laws.

fitting.py dispatches a fit to its method (constant_metric/, state_dependent/, gmr.py) with
the options of options.py; em.py is the EM every method starts from.
"""

from cdsp.learn.fitting import fit
from cdsp.learn.options import StateDependentOptions

__all__ = ["StateDependentOptions", "fit"]
