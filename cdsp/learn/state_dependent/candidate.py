"""A ``cdsp-sd`` candidate and its certificate: the dense check of the pointwise condition on the region."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from cdsp.certificates.contraction import verify_pointwise_condition
from cdsp.certificates.region import Box
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.learn.options import StateDependentOptions

#: The certified sublevel is the minimum of V on the box's faces times this (sampling safety).
LEVEL_SAFETY = 0.98


@dataclasses.dataclass
class StateDependentCandidate:
    """A verified (or refused) state-dependent solution.

    Attributes:
        label: what produced it (``"regression K=6 (constant M)"``, ``"convex step 3 from ..."``).
        metric_mixture: the weights w_j of ``M(z) = sum_j w_j(z) M_j``.
        metrics: the M_j, shape (Km, d, d).
        verification: :func:`certificate`'s result.
    """

    label: str
    mixture: GaussianMixture
    a: np.ndarray
    metric_mixture: GaussianMixture
    metrics: np.ndarray
    verification: dict[str, Any]
    status: str
    iterations: int
    seconds: float

    @property
    def passed(self) -> bool:
        return bool(self.verification["margin"] < 0)


def certificate(mixture, a, weights, metrics, gamma, box: Box, options: StateDependentOptions) -> dict[str, Any]:
    """The dense check on the box's grid, and the certified sublevel (scaled units)."""
    return verify_pointwise_condition(mixture, a, weights, metrics, gamma, box, options.check_per_axis,
                                      level_safety=LEVEL_SAFETY)  # fmt: skip
