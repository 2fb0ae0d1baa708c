"""The numbers every primitive needs, certified or not: finite, in range, well formed.

Shared by the constant-metric and the pointwise certificate (:mod:`cdsp.certificates.checker`
runs them first). A malformed number is a :class:`~cdsp.exceptions.ParameterError`; a metric or
a rate that cannot carry a certificate is a :class:`~cdsp.exceptions.CertificateError` naming
the condition.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import CertificateError, ParameterError

#: M (and each M_j) must have lambda_min >= this times lambda_max: a metric closer to singular
#: makes "distance" meaningless at float64 precision (the Euclidean error may grow by
#: sqrt(cond M) on the way to the goal, and cond above 1e9 is beyond what the fit produces).
MIN_EIGENVALUE_RATIO = 1e-9
#: M is symmetric to rounding: max |M - M^T| <= this times max |M|.
SYMMETRY_TOL = 1e-9
#: The goal's coordinates and the scales L and T lie within these sizes, so that squared distances
#: and velocities (products of a few of them) stay representable in float64.
SCALE_LIMITS = (1e-100, 1e100)
#: Relative tolerance between a stored value of the certificate and its re-computation.
REVERIFY_TOL = 1e-6


def refused(condition: str, detail: str, info: Mapping[str, Any] | None = None, worst: float = float("nan")) -> CertificateError:
    """The error for a failed certificate condition (the fit's solver status attached when known)."""
    status = str((info or {}).get("solver_status", "unknown")) if isinstance(info, dict) else "unknown"
    return CertificateError(f"contraction check failed ({condition}): {detail}; the model is refused",
                            status=status, worst_eigenvalue=float(worst), condition=condition)  # fmt: skip


def finite_array(value: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a float64 array, refusing non-numbers and NaN/inf (ParameterError)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be an array of numbers") from None
    if shape is not None and array.shape != shape:
        raise ParameterError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"{name} contains NaN or inf")
    return array


def is_number(value: Any) -> bool:
    """Whether ``value`` is a real number (booleans are not)."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


def finite_positive(value: Any, name: str) -> float:
    """``value`` as a finite float > 0 (ParameterError otherwise; booleans are not numbers)."""
    if not is_number(value):
        raise ParameterError(f"{name} must be a positive number, got {value!r}")
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"{name} must be a finite positive number, got {value!r}")
    return value


def check_mixture(mixture: GaussianMixture, name: str) -> None:
    """Finite means; priors positive summing to 1; covariances symmetric positive definite (ParameterError)."""
    priors, means, covariances = mixture.priors, mixture.means, mixture.covariances
    for label, array in (("priors", priors), ("means", means), ("covariances", covariances)):
        if not np.all(np.isfinite(array)):
            raise ParameterError(f"{name}: {label} contain NaN or inf")
    if np.any(priors <= 0) or abs(float(priors.sum()) - 1.0) > 1e-9:
        raise ParameterError(f"{name}: priors must be positive and sum to 1, got {np.round(priors, 6).tolist()}")
    scale = np.abs(covariances).max(axis=(1, 2))
    if np.any(np.abs(covariances - np.swapaxes(covariances, 1, 2)).max(axis=(1, 2)) > SYMMETRY_TOL * scale):
        raise ParameterError(f"{name}: covariances must be symmetric")
    if np.linalg.eigvalsh(covariances).min() <= 0:
        raise ParameterError(f"{name}: covariances must be positive definite")


def check_metric(metric: Any, name: str, info: Mapping[str, Any] | None = None) -> np.ndarray:
    """A finite, symmetric, positive definite metric above the eigenvalue floor (CertificateError)."""
    m = np.asarray(metric, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise refused(f"{name} square", f"{name} has shape {m.shape}", info)
    if not np.all(np.isfinite(m)):
        raise refused(f"{name} finite", f"{name} contains NaN or inf", info)
    scale = float(np.abs(m).max())
    asymmetry = float(np.abs(m - m.T).max())
    if not scale > 0 or asymmetry > SYMMETRY_TOL * scale:
        raise refused(f"{name} symmetric", f"max |{name} - {name}^T| = {asymmetry:.3g} for max |{name}| = {scale:.3g}", info)
    eig = np.linalg.eigvalsh(0.5 * (m + m.T))
    if not (eig[0] > 0 and eig[0] >= MIN_EIGENVALUE_RATIO * eig[-1]):
        raise refused(f"{name} positive definite",
                      f"eigenvalues {np.array2string(eig, precision=4)}: need lambda_min > 0 and lambda_min >= "
                      f"{MIN_EIGENVALUE_RATIO:g} lambda_max", info)  # fmt: skip
    return m


def check_rate(gamma: Any, info: Mapping[str, Any] | None = None) -> float:
    """The contraction rate: finite and > 0 (CertificateError)."""
    if gamma is None or not is_number(gamma):
        raise refused("gamma > 0", f"the contraction rate gamma must be a positive number, got {gamma!r}", info)
    if not (np.isfinite(gamma) and gamma > 0):
        raise refused("gamma > 0", f"the contraction rate gamma must be finite and > 0, got {float(gamma)!r}", info)
    return float(gamma)


def check_field_numbers(goal: np.ndarray, length_scale: float, time_scale: float, mixture: GaussianMixture,
                        a: np.ndarray, b: np.ndarray) -> None:  # fmt: skip
    """The numbers every position field needs, certified or not (ParameterError)."""
    low, high = SCALE_LIMITS
    goal = finite_array(goal, "goal")
    if goal.size and np.abs(goal).max() > high:
        raise ParameterError(f"the goal's coordinates must be at most {high:g} in size, got {np.abs(goal).max():.3g}")
    for name, value in (("length_scale L", length_scale), ("time_scale T", time_scale)):
        value = finite_positive(value, name)
        if not low <= value <= high:
            raise ParameterError(f"{name} must lie in [{low:g}, {high:g}] (squared distances must stay representable), got {value:g}")
    check_mixture(mixture, "mixture")
    finite_array(a, "a")
    finite_array(b, "b")


def check_equilibrium_at_goal(b: np.ndarray, info: Mapping[str, Any] | None = None) -> None:
    """A certified field has ``b_k = 0`` (CertificateError)."""
    if np.any(b != 0):
        raise refused("b = 0", "a certified field has its equilibrium at the goal: every b_k must be 0", info)
