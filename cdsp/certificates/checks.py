"""The contraction certificate: one check of every stored number, run on fit and on load.

Every primitive built from numbers (by :func:`cdsp.fit` or by :func:`cdsp.io.load`) goes
through this module in its constructor, so "certified" means "this check passed", whatever
the method name says. What is checked (docs/certificate.md says why):

- every stored number is finite: goal, scales, mixture priors/means/covariances, ``A_k``,
  ``b_k``, metric(s), rate; the goal and the scales L, T within :data:`SCALE_LIMITS`; the
  priors are positive and sum to 1, the covariances symmetric positive definite;
- constant metric (``cdsp``, ``seds``): ``b_k = 0``; ``M`` symmetric to rounding
  (:data:`SYMMETRY_TOL`), positive definite with ``lambda_min(M) >= MIN_EIGENVALUE_RATIO
  lambda_max(M) > 0``; ``gamma`` finite and > 0; ``A_k^T M + M A_k + gamma M`` negative definite
  for every k, beyond rounding (:data:`LMI_TOL` of its scale) and at least as negative as the
  value the model states it was certified with (``info["lmi_max_eig"]``);
- state-dependent metric (``cdsp-sd``): each ``M_j`` as ``M`` above (so ``M(x)``, a convex
  combination, is uniformly positive definite), the metric mixture as the field's, ``gamma > 0``;
  the region's box contains the goal and its check grid is at least :data:`MIN_CHECK_PER_AXIS`
  per axis (at most :data:`MAX_CHECK_STATES` states); the pointwise condition is re-verified on
  that grid: the stored margin and Lipschitz estimate must be what the re-verification gives
  (:data:`REVERIFY_TOL`), the stored level no more than it gives: a file whose region was
  enlarged or edited is refused;
- a time law: its bounds (:data:`cdsp.timing.time_law.RHO_LIMITS`, level, gain, coupling, checked by
  :class:`~cdsp.timing.time_law.TimeLaw`), its duration within :data:`DURATION_LIMITS` of the field's
  time scale, its nominal starts within the field's length scale of the goal;
- orientation and pose primitives: each part (their constructors run the checks above).

A ``gmr`` model carries no certificate: its numbers must still be finite, and it is reported as
uncertified. Failures raise :class:`~cdsp.exceptions.CertificateError` naming the condition;
:func:`cdsp.io.load` turns that into a :class:`~cdsp.exceptions.ModelFileError` naming the file.

The module also gives the explicit-Euler step limit a rollout sub-steps to
(:func:`euler_step_limit`): under it a certified constant-metric field's Euler steps shrink the
generalised distance at every step.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from cdsp.exceptions import CertificateError, ParameterError

#: M (and each M_j) must have lambda_min >= this times lambda_max: a metric closer to singular
#: makes "distance" meaningless at float64 precision (the Euclidean error may grow by
#: sqrt(cond M) on the way to the goal, and cond above 1e9 is beyond what the fit produces).
MIN_EIGENVALUE_RATIO = 1e-9
#: M is symmetric to rounding: max |M - M^T| <= this times max |M|.
SYMMETRY_TOL = 1e-9
#: The LMIs' largest eigenvalue must be below -LMI_TOL * lambda_max(M) (max_k |A_k| + gamma):
#: a negative value within rounding of zero is not a certificate.
LMI_TOL = 1e-12
#: The goal's coordinates and the scales L and T lie within these sizes, so that squared distances
#: and velocities (products of a few of them) stay representable in float64.
SCALE_LIMITS = (1e-100, 1e100)
#: Relative tolerance between a stored value of the certificate and its re-computation.
REVERIFY_TOL = 1e-6
#: The state-dependent check grid: at least this many cells per axis, at most this many states.
MIN_CHECK_PER_AXIS = 16
MAX_CHECK_STATES = 2_000_000
#: A time law's duration must lie within these multiples of the field's time scale T.
DURATION_LIMITS = (1e-3, 1e3)
#: Explicit Euler: the step limit is this fraction of the largest step that never increases the
#: generalised distance (:func:`euler_step_limit`). Any fraction below 1 makes every step shrink
#: the distance strictly (the M-norm of I + h A_k is convex in h, 1 at h = 0 and at the largest
#: step, so below 1 in between); 0.9 keeps a margin without sub-stepping the steps the benchmarks
#: take (0.55-0.67 of the largest step on the synthetic orientations; 0.5 split each of them in two).
EULER_SAFETY = 0.9


@dataclasses.dataclass(frozen=True)
class Certificate:
    """What the check found for one field.

    Attributes:
        certified: whether the field carries a contraction certificate that passed every
            condition (False for ``gmr``, which has none).
        kind: ``"constant metric"``, ``"state-dependent metric"`` or ``"none"``.
        worst: the largest eigenvalue of the LMIs (constant metric) or of the pointwise
            condition on the check grid (state-dependent); None without a certificate.
        conditions: the conditions that were checked, in words.
    """

    certified: bool
    kind: str
    worst: float | None
    conditions: tuple[str, ...]


def _fail(condition: str, detail: str, info: Any = None, worst: float = float("nan")) -> CertificateError:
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


def finite_positive(value: Any, name: str) -> float:
    """``value`` as a finite float > 0 (ParameterError otherwise; booleans are not numbers)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a positive number, got {value!r}")
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"{name} must be a finite positive number, got {value!r}")
    return value


def check_mixture(mixture: Any, name: str) -> None:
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


def check_metric(metric: Any, name: str, info: Any = None) -> np.ndarray:
    """A finite, symmetric, positive definite metric above the eigenvalue floor (CertificateError)."""
    m = np.asarray(metric, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise _fail(f"{name} square", f"{name} has shape {m.shape}", info)
    if not np.all(np.isfinite(m)):
        raise _fail(f"{name} finite", f"{name} contains NaN or inf", info)
    scale = float(np.abs(m).max())
    asymmetry = float(np.abs(m - m.T).max())
    if not scale > 0 or asymmetry > SYMMETRY_TOL * scale:
        raise _fail(f"{name} symmetric", f"max |{name} - {name}^T| = {asymmetry:.3g} for max |{name}| = {scale:.3g}", info)
    eig = np.linalg.eigvalsh(0.5 * (m + m.T))
    if not (eig[0] > 0 and eig[0] >= MIN_EIGENVALUE_RATIO * eig[-1]):
        raise _fail(f"{name} positive definite",
                    f"eigenvalues {np.array2string(eig, precision=4)}: need lambda_min > 0 and lambda_min >= "
                    f"{MIN_EIGENVALUE_RATIO:g} lambda_max", info)  # fmt: skip
    return m


def check_rate(gamma: Any, info: Any = None) -> float:
    """The contraction rate: finite and > 0 (CertificateError)."""
    if gamma is None or isinstance(gamma, (bool, np.bool_)) or not isinstance(gamma, (int, float, np.integer, np.floating)):
        raise _fail("gamma > 0", f"the contraction rate gamma must be a positive number, got {gamma!r}", info)
    if not (np.isfinite(gamma) and gamma > 0):
        raise _fail("gamma > 0", f"the contraction rate gamma must be finite and > 0, got {float(gamma)!r}", info)
    return float(gamma)


def lmi_tolerance(a: np.ndarray, metric: np.ndarray, gamma: float) -> float:
    """How negative the LMIs' largest eigenvalue must be to be more than rounding (see :data:`LMI_TOL`)."""
    with np.errstate(over="ignore", invalid="ignore"):  # absurd sizes give inf: the LMI test then fails
        size = float(np.linalg.norm(a, ord=2, axis=(1, 2)).max()) + gamma
        return LMI_TOL * float(np.linalg.eigvalsh(metric)[-1]) * size


def check_field_numbers(field: Any) -> None:
    """The numbers every position field needs, certified or not (ParameterError)."""
    low, high = SCALE_LIMITS
    goal = finite_array(field.goal, "goal")
    if goal.size and np.abs(goal).max() > high:
        raise ParameterError(f"the goal's coordinates must be at most {high:g} in size, got {np.abs(goal).max():.3g}")
    for name, value in (("length_scale L", field.length_scale), ("time_scale T", field.time_scale)):
        value = finite_positive(value, name)
        if not low <= value <= high:
            raise ParameterError(f"{name} must lie in [{low:g}, {high:g}] (squared distances must stay representable), got {value:g}")
    check_mixture(field.mixture, "mixture")
    finite_array(field.a, "a")
    finite_array(field.b, "b")


def check_lmis(a: np.ndarray, metric: Any, gamma: Any, info: Any = None) -> float:
    """M, gamma and ``A_k^T M + M A_k + gamma M < 0`` (the constant-metric conditions on A, M, gamma).

    For a fit to sort out candidates before building a primitive from one.

    Returns:
        The LMIs' largest eigenvalue (negative).

    Raises:
        CertificateError: naming the condition that fails.
    """
    from cdsp.certificates.contraction import lmi_max_eigenvalue

    a = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise _fail("A finite", "the matrices A_k contain NaN or inf", info)
    metric = check_metric(metric, "M", info)
    if a.ndim != 3 or metric.shape != a.shape[1:]:
        raise _fail("M square", f"M has shape {metric.shape} for matrices A_k of shape {a.shape}", info)
    gamma = check_rate(gamma, info)
    worst = lmi_max_eigenvalue(a, metric, gamma)
    tol = lmi_tolerance(a, metric, gamma)
    if not worst < -tol:
        raise _fail("A_k^T M + M A_k + gamma M < 0",
                    f"largest eigenvalue {worst:.3g} (must be below -{tol:.2g})", info, worst)  # fmt: skip
    return float(worst)


def check_constant_metric(field: Any) -> Certificate:
    """The whole certificate of a ``cdsp``/``seds`` field (see the module docstring)."""
    info = field.info
    check_field_numbers(field)
    if np.any(field.b != 0):
        raise _fail("b = 0", "a certified field has its equilibrium at the goal: every b_k must be 0", info)
    worst = check_lmis(field.a, field.metric, field.gamma, info)
    stated = info.get("lmi_max_eig")
    if isinstance(stated, (int, float)) and not isinstance(stated, bool) and np.isfinite(stated):
        if worst > stated + REVERIFY_TOL * abs(stated):
            raise _fail("stated margin",
                        f"the LMIs' largest eigenvalue is {worst:.6g}, above the {stated:.6g} the model states it "
                        "was certified with", info, worst)  # fmt: skip
    return Certificate(True, "constant metric", worst, (
        "finite numbers", "mixture", "b = 0", "M symmetric positive definite", "gamma > 0",
        "A_k^T M + M A_k + gamma M < 0")
    )  # fmt: skip


def uncertified(field: Any) -> Certificate:
    """A ``gmr`` field: finite numbers, no certificate."""
    check_field_numbers(field)
    return Certificate(False, "none", None, ("finite numbers", "mixture"))


def check_state_dependent(field: Any) -> Certificate:
    """The whole certificate of a ``cdsp-sd`` field, the dense re-verification included."""
    info = field.info
    check_field_numbers(field)
    if np.any(field.b != 0):
        raise _fail("b = 0", "a certified field has its equilibrium at the goal: every b_k must be 0", info)
    check_rate(field.gamma, info)
    check_mixture(field.metric_mixture, "metric mixture")
    for j, m_j in enumerate(field.metrics):
        check_metric(m_j, f"M_{j}", info)
    region = field.certified_region
    for name in ("level", "margin", "lipschitz_margin"):
        if not np.isfinite(getattr(region, name)):
            raise _fail("region finite", f"the certified region's {name} is not finite", info)
    if not region.level > 0:
        raise _fail("region level > 0", f"the certified level {region.level!r} must be positive", info)
    if not region.box.strictly_contains(field.goal):
        raise _fail("goal inside the region", f"the region box {region.box.to_dict()} does not contain the goal", info)
    per_axis = region.per_axis
    if per_axis < MIN_CHECK_PER_AXIS or float(per_axis) ** field.dim > MAX_CHECK_STATES:
        raise _fail("check grid",
                    f"{per_axis} check cells per axis: need at least {MIN_CHECK_PER_AXIS} and at most "
                    f"{MAX_CHECK_STATES} states in all", info)  # fmt: skip
    check = field.verify()
    margin = float(check["margin"])
    if not margin < 0:
        raise _fail("pointwise condition < 0",
                    f"largest eigenvalue of J^T M + M J + Mdot + gamma M on the check grid is {margin:.3g}", info, margin)
    for name, stored, found in (("margin", region.margin, margin),
                                ("lipschitz_margin", region.lipschitz_margin, float(check["lipschitz_margin"]))):
        if abs(stored - found) > REVERIFY_TOL * max(abs(stored), abs(found)):
            raise _fail("stored region re-verified",
                        f"the stored {name} {stored:.6g} is not what the check on its box gives ({found:.6g}): "
                        "the certified region was edited or is stale", info, margin)  # fmt: skip
    level = float(check["level"]) * field.length_scale**2  # a smaller stored level is a smaller, still certified set
    if region.level > level * (1.0 + REVERIFY_TOL):
        raise _fail("stored region re-verified",
                    f"the stored level {region.level:.6g} is above what the check on its box gives ({level:.6g}): "
                    "the certified region was edited or is stale", info, margin)  # fmt: skip
    return Certificate(True, "state-dependent metric", margin, (
        "finite numbers", "mixtures", "b = 0", "every M_j symmetric positive definite", "gamma > 0",
        "pointwise condition < 0 on the stored region's grid", "stored margin and level re-verified")
    )  # fmt: skip


def check_time_law(law: Any, field: Any) -> None:
    """A time law on a field: the bounds :class:`~cdsp.timing.time_law.TimeLaw` checks, its duration and starts.

    Raises:
        ParameterError: a bound outside its limits.
    """
    low, high = DURATION_LIMITS
    ratio = law.duration / field.time_scale
    if not (low <= ratio <= high):
        raise ParameterError(f"the time law's duration {law.duration:.4g} s is {ratio:.3g} times the field's time scale "
                             f"{field.time_scale:.4g} s; a law must last {low:g} to {high:g} times it")  # fmt: skip
    starts = law.nominal_starts
    if starts is not None:
        if starts.shape[1] != field.dim:
            raise ParameterError(f"the time law's nominal starts have dimension {starts.shape[1]}, the field {field.dim}")
        with np.errstate(over="ignore"):  # an absurd start overflows to inf, which is refused below
            farthest = float(np.linalg.norm(starts, axis=1).max())
        if farthest > field.length_scale * (1.0 + REVERIFY_TOL):
            raise ParameterError(f"the time law's nominal starts lie up to {farthest:.4g} from the goal, beyond the "
                                 f"field's length scale {field.length_scale:.4g} (the demonstrations' farthest sample)")


def euler_step_limit(a: np.ndarray, metric: np.ndarray | None) -> float:
    """The explicit-Euler step limit h (in scaled time t / T) for ``zdot = sum_k h_k A_k z``.

    With a constant metric M, a step ``z+ = (I + h J) z``, ``J = sum_k h_k A_k``, does not increase
    ``|z|_M`` when ``h (A_k^T M A_k) <= -(A_k^T M + M A_k)`` for every k (the M-norm of
    ``I + h A_k`` is at most 1, and the norm is convex in A), i.e. for
    ``h <= 1 / max_k lambda_max(P_k^-1 A_k^T M A_k)`` with ``P_k = -(A_k^T M + M A_k)``; any smaller
    step does the same. The limit is :data:`EULER_SAFETY` times that, so each step shrinks the
    distance strictly. Without a constant metric (``cdsp-sd``, ``gmr``) it is the same fraction of
    the smallest ``2 |Re lambda| / |lambda|^2`` over the stable eigenvalues of the A_k and of
    ``1 / max_k |A_k|``: a spectral estimate, no guarantee.

    Returns:
        h >= 0 (inf for a field with A = 0; 0 when the sizes are beyond float64: no step is stable).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # absurd sizes give a limit of 0
        return _euler_step_limit(a, metric)


def _euler_step_limit(a: np.ndarray, metric: np.ndarray | None) -> float:
    limits = []
    if metric is not None:
        for a_k in a:
            p = -(a_k.T @ metric + metric @ a_k)
            q = a_k.T @ metric @ a_k
            top = float(np.linalg.eigvals(np.linalg.solve(p, q)).real.max())
            if top > 0:
                limits.append(1.0 / top)
    else:
        for a_k in a:
            lam = np.linalg.eigvals(a_k)
            stable = lam[lam.real < 0]
            if stable.size:
                limits.append(float(np.min(2.0 * -stable.real / np.abs(stable) ** 2)))
        norm = float(np.linalg.norm(a, ord=2, axis=(1, 2)).max())
        if norm > 0:
            limits.append(1.0 / norm)
    limit = EULER_SAFETY * min(limits) if limits else float("inf")
    return limit if limit > 0 else 0.0  # NaN (from inf / inf) counts as no usable step
