"""The pointwise certificate (method ``cdsp-sd``): a state-dependent metric on a region.

With ``M(z) = sum_j w_j(z) M_j`` the condition ``J^T M + M J + Mdot + gamma M < 0`` holds on a
dense grid over a box, and the certified region is a sublevel of ``V`` inside it
(:class:`cdsp.certificates.region.CertifiedRegion`). :func:`check_pointwise` re-verifies the
stored region on its grid and returns the :class:`PointwiseCertificate`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from cdsp.certificates.constant_metric import check_lmis
from cdsp.certificates.numbers import (
    REVERIFY_TOL,
    check_metric,
    check_mixture,
    check_rate,
    refused,
)
from cdsp.certificates.region import CertifiedRegion
from cdsp.data.gaussian_mixture import GaussianMixture

#: The check grid: at least this many cells per axis, at most this many states.
MIN_CHECK_PER_AXIS = 16
MAX_CHECK_STATES = 2_000_000

CONDITIONS = ("finite numbers", "mixtures", "b = 0", "every M_j symmetric positive definite", "gamma > 0",
              "pointwise condition < 0 on the stored region's grid", "stored margin and level re-verified")  # fmt: skip
#: What is checked for a global region (one constant metric: its LMIs, not a grid).
GLOBAL_CONDITIONS = ("finite numbers", "mixtures", "b = 0", "every M_j symmetric positive definite", "gamma > 0",
                     "every M_j the same M", "A_k^T M + M A_k + gamma M < 0 for every k",
                     "stored margin re-verified")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class PointwiseCertificate:
    """What the check found for a field certified by a state-dependent metric on a region.

    The values are the stored region's, each re-verified on its grid (to :data:`REVERIFY_TOL`).

    Attributes:
        gamma: the contraction rate in scaled time.
        margin: the largest eigenvalue of ``J^T M + M J + Mdot + gamma M`` on the grid (negative).
        lipschitz_margin: ``margin`` plus a Lipschitz estimate times half a grid cell.
        level: the certified sublevel of V [data units^2].
        per_axis: check cells per axis (the grid has ``per_axis^d`` states).
        conditions: the conditions that were checked, in words.
    """

    gamma: float
    margin: float
    lipschitz_margin: float
    level: float
    per_axis: int
    conditions: tuple[str, ...] = CONDITIONS

    kind = "state-dependent metric"


def check_region(region: CertifiedRegion, goal: np.ndarray, info: Mapping[str, Any] | None = None) -> None:
    """The stored region is usable: finite, a positive level, the goal inside, a grid within bounds."""
    for name in ("level", "margin", "lipschitz_margin"):
        if not np.isfinite(getattr(region, name)):
            raise refused("region finite", f"the certified region's {name} is not finite", info)
    if not region.level > 0:
        raise refused("region level > 0", f"the certified level {region.level!r} must be positive", info)
    if not region.box.strictly_contains(goal):
        raise refused("goal inside the region", f"the region box {region.box.to_dict()} does not contain the goal", info)
    per_axis = region.per_axis
    if per_axis < MIN_CHECK_PER_AXIS or float(per_axis) ** len(goal) > MAX_CHECK_STATES:
        raise refused("check grid",
                      f"{per_axis} check cells per axis: need at least {MIN_CHECK_PER_AXIS} and at most "
                      f"{MAX_CHECK_STATES} states in all", info)  # fmt: skip


def check_pointwise(
    *,
    gamma: Any,
    metric_mixture: GaussianMixture,
    metrics: np.ndarray,
    region: CertifiedRegion,
    goal: np.ndarray,
    length_scale: float,
    verify: Callable[[], Mapping[str, Any]],
    a: np.ndarray | None = None,
    info: Mapping[str, Any] | None = None,
) -> PointwiseCertificate:
    """The state-dependent conditions, the dense re-verification of the stored region included.

    A global region (:attr:`CertifiedRegion.is_global`) is checked by :func:`check_global`
    instead of the grid.

    Args:
        verify: runs the dense check on the region's grid (:meth:`StateDependentPrimitive.verify`).
        a: the field's A_k, shape (K, d, d) (needed for a global region).

    Raises:
        CertificateError: naming the condition that fails.
    """
    gamma = check_rate(gamma, info)
    check_mixture(metric_mixture, "metric mixture")
    for j, m_j in enumerate(metrics):
        check_metric(m_j, f"M_{j}", info)
    if region.is_global:
        return check_global(gamma=gamma, a=a, metrics=metrics, region=region, goal=goal, info=info)
    check_region(region, goal, info)
    check = verify()
    margin = float(check["margin"])
    if not margin < 0:
        raise refused("pointwise condition < 0",
                      f"largest eigenvalue of J^T M + M J + Mdot + gamma M on the check grid is {margin:.3g}", info, margin)
    for name, stored, found in (("margin", region.margin, margin),
                                ("lipschitz_margin", region.lipschitz_margin, float(check["lipschitz_margin"]))):
        if abs(stored - found) > REVERIFY_TOL * max(abs(stored), abs(found)):
            raise refused("stored region re-verified",
                          f"the stored {name} {stored:.6g} is not what the check on its box gives ({found:.6g}): "
                          "the certified region was edited or is stale", info, margin)  # fmt: skip
    level = float(check["level"]) * length_scale**2  # a smaller stored level is a smaller, still certified set
    if region.level > level * (1.0 + REVERIFY_TOL):
        raise refused("stored region re-verified",
                      f"the stored level {region.level:.6g} is above what the check on its box gives ({level:.6g}): "
                      "the certified region was edited or is stale", info, margin)  # fmt: skip
    return PointwiseCertificate(gamma, float(region.margin), float(region.lipschitz_margin), float(region.level),
                                int(region.per_axis))  # fmt: skip


def check_global(*, gamma: float, a: np.ndarray | None, metrics: np.ndarray, region: CertifiedRegion, goal: np.ndarray,
                 info: Mapping[str, Any] | None = None) -> PointwiseCertificate:  # fmt: skip
    """A global region: every M_j the same matrix M, its LMIs negative, the stored margin theirs.

    With ``M_j = M`` for every j, Mdot = 0 and ``J^T M + M J + gamma M`` is the convex
    combination ``sum_k h_k (A_k^T M + M A_k + gamma M)`` at every state: negative definite
    everywhere when each LMI is.

    Raises:
        CertificateError: the M_j differ, an LMI fails, the goal is outside the stored box, or
            the stored margins are not the LMIs' largest eigenvalue.
    """
    if a is None:
        raise refused("global region", "a global region needs the field's matrices A_k to re-verify", info)
    if not region.box.strictly_contains(goal):
        raise refused("goal inside the region", f"the region box {region.box.to_dict()} does not contain the goal", info)
    metrics = np.asarray(metrics, dtype=np.float64)
    differ = [j for j in range(1, len(metrics)) if not np.array_equal(metrics[j], metrics[0])]
    if differ:
        raise refused("global region: one constant metric",
                      f"a global region needs every M_j equal, but M_{differ[0]} differs from M_0 "
                      f"(largest difference {np.abs(metrics[differ[0]] - metrics[0]).max():.3g})", info)  # fmt: skip
    lmis = check_lmis(a, metrics[0], gamma, info)
    worst = float(lmis.lmi_max_eig)
    for name in ("margin", "lipschitz_margin"):
        stored = float(getattr(region, name))
        if abs(stored - worst) > REVERIFY_TOL * max(abs(stored), abs(worst)):
            raise refused("stored region re-verified",
                          f"the stored {name} {stored:.6g} of the global region is not the LMIs' largest eigenvalue "
                          f"({worst:.6g}): the certified region was edited or is stale", info, worst)  # fmt: skip
    return PointwiseCertificate(gamma, worst, worst, float("inf"), int(region.per_axis),
                                conditions=GLOBAL_CONDITIONS)  # fmt: skip
