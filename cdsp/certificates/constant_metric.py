"""The constant-metric certificate (methods ``cdsp``, ``seds``): the LMIs in one metric M.

``A_k^T M + M A_k + gamma M < 0`` for every k, with M symmetric positive definite and
``gamma > 0``, makes ``|x(t) - goal|_M <= exp(-gamma t / (2 T)) |x(0) - goal|_M`` from any
start (docs/certificate.md). :func:`certify_constant_metric` checks the conditions and returns
the :class:`ConstantMetricCertificate` saying what it found.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.certificates.numbers import (
    REVERIFY_TOL,
    check_metric,
    check_rate,
    is_number,
    refused,
)

#: The LMIs' largest eigenvalue must be below -LMI_TOL * lambda_max(M) (max_k |A_k| + gamma):
#: a negative value within rounding of zero is not a certificate.
LMI_TOL = 1e-12

CONDITIONS = ("finite numbers", "mixture", "b = 0", "M symmetric positive definite", "gamma > 0",
              "A_k^T M + M A_k + gamma M < 0")  # fmt: skip


@dataclasses.dataclass(frozen=True, eq=False)
class ConstantMetricCertificate:
    """What the check found for a field certified by one metric M (goal-centred scaled units).

    Attributes:
        metric: M, shape (d, d), read-only.
        gamma: the contraction rate in scaled time.
        lmi_max_eig: the largest eigenvalue of ``A_k^T M + M A_k + gamma M`` over k (negative).
        tolerance: how far below 0 it had to be (:func:`lmi_tolerance`).
        conditions: the conditions that were checked, in words.
    """

    metric: np.ndarray
    gamma: float
    lmi_max_eig: float
    tolerance: float
    conditions: tuple[str, ...] = CONDITIONS

    kind = "constant metric"

    @property
    def margin(self) -> float:
        """The largest eigenvalue of the certified condition (here the LMIs'); negative."""
        return self.lmi_max_eig


def lmi_tolerance(a: np.ndarray, metric: np.ndarray, gamma: float) -> float:
    """How negative the LMIs' largest eigenvalue must be to be more than rounding (see :data:`LMI_TOL`)."""
    with np.errstate(over="ignore", invalid="ignore"):  # absurd sizes give inf: the LMI test then fails
        size = float(np.linalg.norm(a, ord=2, axis=(1, 2)).max()) + gamma
        return LMI_TOL * float(np.linalg.eigvalsh(metric)[-1]) * size


def check_lmis(a: np.ndarray, metric: Any, gamma: Any, info: Mapping[str, Any] | None = None) -> ConstantMetricCertificate:
    """M, gamma and ``A_k^T M + M A_k + gamma M < 0`` (the constant-metric conditions on A, M, gamma).

    For a fit to sort out candidates before building a primitive from one.

    Returns:
        The certificate (its ``lmi_max_eig`` is negative).

    Raises:
        CertificateError: naming the condition that fails.
    """
    a = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise refused("A finite", "the matrices A_k contain NaN or inf", info)
    metric = check_metric(metric, "M", info)
    if a.ndim != 3 or metric.shape != a.shape[1:]:
        raise refused("M square", f"M has shape {metric.shape} for matrices A_k of shape {a.shape}", info)
    gamma = check_rate(gamma, info)
    worst = float(lmi_max_eigenvalue(a, metric, gamma))
    tol = lmi_tolerance(a, metric, gamma)
    if not worst < -tol:
        raise refused("A_k^T M + M A_k + gamma M < 0",
                      f"largest eigenvalue {worst:.3g} (must be below -{tol:.2g})", info, worst)  # fmt: skip
    return ConstantMetricCertificate(readonly_copy(metric), gamma, worst, tol)


def check_stated_margin(certificate: ConstantMetricCertificate, info: Mapping[str, Any]) -> None:
    """The LMIs at least as negative as the value the model states it was certified with (``info["lmi_max_eig"]``)."""
    stated = info.get("lmi_max_eig")
    if is_number(stated) and np.isfinite(stated):
        worst = certificate.lmi_max_eig
        if worst > stated + REVERIFY_TOL * abs(stated):
            raise refused("stated margin",
                          f"the LMIs' largest eigenvalue is {worst:.6g}, above the {stated:.6g} the model states it "
                          "was certified with", info, worst)  # fmt: skip
