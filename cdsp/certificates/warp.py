"""The certificate of a field in warped coordinates (method ``cdsp-warp``): a diffeomorphism and the LMIs.

The field is ``xdot = J_phi(z)^-1 f(y)`` with ``z = (x - goal) / L``, ``y = goal + L (phi(z) - phi(0))``
and ``f`` a constant-metric field towards ``goal`` (:mod:`cdsp.certificates.constant_metric`). Along
it, ``y(t)`` follows ``f`` exactly, so ``|y(t) - goal|_M`` decays like ``exp(-gamma t / (2 T))``: the
field contracts in the state-dependent metric ``J_phi^T M J_phi / L^2`` everywhere, and every start
reaches the goal, because ``phi`` is a diffeomorphism of R^d (:mod:`cdsp.data.warp`) that keeps the
goal where it is. Both parts are checked from the stored numbers: every warp step finite, with a
radius > 0 and an invertibility margin of at least :data:`MIN_STEP_MARGIN`, and at least the margin
the model states; the latent field through its own constant-metric check.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp.certificates.constant_metric import ConstantMetricCertificate
from cdsp.certificates.numbers import REVERIFY_TOL, is_number, refused
from cdsp.data.warp import GaussianWarp

#: Every warp step's invertibility margin ``1 - |v| sqrt(2) exp(-1/2) / rho`` must be at least this:
#: any positive margin makes the step a diffeomorphism, and this floor keeps the inverse well
#: conditioned (the Jacobian's determinant is at least the margin; the fit builds steps with 0.1).
MIN_STEP_MARGIN = 1e-3
#: A warp has at most this many steps (the fit makes at most a few hundred): bounds a load's work.
MAX_STEPS = 10_000
#: Centres and translations at most this large, radii within these bounds (scaled coordinates, where
#: the motion's size is 1): far beyond any fitted warp, and squares stay representable in float64.
MAX_WARP_SIZE = 1e6
RADIUS_LIMITS = (1e-6, 1e6)

CONDITIONS = ("warp steps finite, radii > 0, sizes within limits", f"every warp step's invertibility margin >= {MIN_STEP_MARGIN:g}",
              "stated warp margin re-verified", "latent field: A_k^T M + M A_k + gamma M < 0 (constant metric)")  # fmt: skip


@dataclasses.dataclass(frozen=True, eq=False)
class WarpedCertificate:
    """What the check found for a field contracting in warped coordinates.

    Attributes:
        latent: the latent field's constant-metric certificate (its metric M, rate and LMIs).
        warp_margin: the least invertibility margin over the warp's steps (1 with no step).
        warp_steps: how many steps the warp has.
        conditions: the conditions that were checked, in words.
    """

    latent: ConstantMetricCertificate
    warp_margin: float
    warp_steps: int
    conditions: tuple[str, ...] = CONDITIONS

    kind = "warped constant metric"

    @property
    def margin(self) -> float:
        """The latent LMIs' largest eigenvalue (negative: contracting)."""
        return self.latent.margin

    @property
    def gamma(self) -> float:
        return self.latent.gamma


def check_warp(warp: GaussianWarp, info: Mapping[str, Any] | None = None) -> float:
    """Every step of ``warp`` finite, with radius > 0 and margin >= :data:`MIN_STEP_MARGIN`, and the stated margin.

    Returns:
        The least step margin (1.0 for the identity).

    Raises:
        CertificateError: naming the step and the condition that fails.
    """
    if warp.n_steps > MAX_STEPS:
        raise refused("warp size", f"the warp has {warp.n_steps} steps, more than {MAX_STEPS}", info)
    for name, array in (("centres", warp.centres), ("vectors", warp.vectors), ("radii", warp.radii)):
        if not np.all(np.isfinite(array)):
            raise refused("warp steps finite", f"the warp's {name} contain NaN or inf", info)
    if np.any(warp.radii <= 0):
        step = int(np.flatnonzero(warp.radii <= 0)[0])
        raise refused("warp radii > 0", f"step {step} has radius {warp.radii[step]:g}", info)
    low, high = RADIUS_LIMITS
    for name, array in (("centres", warp.centres), ("vectors", warp.vectors)):
        if array.size and np.abs(array).max() > MAX_WARP_SIZE:
            raise refused("warp sizes", f"the warp's {name} reach {np.abs(array).max():.3g}, beyond {MAX_WARP_SIZE:g}", info)
    if warp.n_steps and not (low <= warp.radii.min() and warp.radii.max() <= high):
        raise refused("warp sizes", f"the warp's radii span [{warp.radii.min():.3g}, {warp.radii.max():.3g}], "
                      f"outside [{low:g}, {high:g}]", info)  # fmt: skip
    margins = warp.step_margins()
    worst = float(margins.min(initial=1.0))
    if not worst >= MIN_STEP_MARGIN:
        step = int(np.argmin(margins))
        raise refused("warp invertibility",
                      f"step {step} has |v| sqrt(2) exp(-1/2) / rho = {1.0 - margins[step]:.6g}, so its margin "
                      f"{margins[step]:.3g} is below {MIN_STEP_MARGIN:g}: the warp may not be a diffeomorphism", info)  # fmt: skip
    stated = (info or {}).get("warp_margin")
    if is_number(stated) and np.isfinite(stated) and worst < stated - REVERIFY_TOL * abs(stated):
        raise refused("stated warp margin",
                      f"the warp's least step margin is {worst:.6g}, below the {stated:.6g} the model states", info)  # fmt: skip
    return worst
