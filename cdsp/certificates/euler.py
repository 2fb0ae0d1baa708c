"""The explicit-Euler step limit rollouts sub-step to, and the sub-step count for a step.

Under the limit a certified constant-metric field's Euler steps shrink the generalised distance
``|x - goal|_M`` at every step (docs/certificate.md, "Rollouts").
"""

from __future__ import annotations

import numpy as np

from cdsp.exceptions import ParameterError

#: Explicit Euler: the step limit is this fraction of the largest step that never increases the
#: generalised distance (:func:`euler_step_limit`). Any fraction below 1 makes every step shrink
#: the distance strictly (the M-norm of I + h A_k is convex in h, 1 at h = 0 and at the largest
#: step, so below 1 in between); 0.9 keeps a margin without sub-stepping the steps the benchmarks
#: take (0.55-0.67 of the largest step on the synthetic orientations; 0.5 split each of them in two).
EULER_SAFETY = 0.9
#: A rollout is refused with a step this many times the field's explicit-Euler step limit or more
#: (it would take that many sub-steps per step).
MAX_SUBSTEPS = 10_000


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
        limits = _metric_limits(a, metric) if metric is not None else _spectral_limits(a)
    limit = EULER_SAFETY * min(limits) if limits else float("inf")
    return limit if limit > 0 else 0.0  # NaN (from inf / inf) counts as no usable step


def _metric_limits(a: np.ndarray, metric: np.ndarray) -> list[float]:
    limits = []
    for a_k in a:
        p = -(a_k.T @ metric + metric @ a_k)
        q = a_k.T @ metric @ a_k
        top = float(np.linalg.eigvals(np.linalg.solve(p, q)).real.max())
        if top > 0:
            limits.append(1.0 / top)
    return limits


def _spectral_limits(a: np.ndarray) -> list[float]:
    limits = []
    for a_k in a:
        lam = np.linalg.eigvals(a_k)
        stable = lam[lam.real < 0]
        if stable.size:
            limits.append(float(np.min(2.0 * -stable.real / np.abs(stable) ** 2)))
    norm = float(np.linalg.norm(a, ord=2, axis=(1, 2)).max())
    if norm > 0:
        limits.append(1.0 / norm)
    return limits


def substeps(dt: float, limit: float) -> int:
    """Euler sub-steps per rollout step of ``dt`` [s] under a step limit [s]: ``ceil(dt / limit)``.

    Raises:
        ParameterError: ``dt`` is :data:`MAX_SUBSTEPS` times the limit or more.
    """
    if limit == np.inf:
        return 1
    ratio = dt / limit if limit > 0 else np.inf
    n = max(1, int(np.ceil(ratio * (1.0 - 1e-12)))) if ratio <= MAX_SUBSTEPS else MAX_SUBSTEPS + 1
    if n > MAX_SUBSTEPS:
        raise ParameterError(
            f"dt = {dt:g} s is {ratio:.3g} times this field's explicit-Euler step limit {limit:.3g} s "
            f"(more than {MAX_SUBSTEPS} sub-steps per step); use a dt of at most {MAX_SUBSTEPS * limit:.3g} s"
        )
    return n
