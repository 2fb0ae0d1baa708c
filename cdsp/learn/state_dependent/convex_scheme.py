"""The convex scheme of ``cdsp-sd``: steps in A_k and M_j together from a certified constant metric.

The start is the best constant-metric candidate plus one broad *background* component at
the goal (:func:`with_background`, certified by the same constant metric). Each step
(:func:`cdsp.learn.state_dependent.convex_step.joint_step`) is a convex problem under the
condition linearised at the current pair; the exact condition is then evaluated with a
backtracking line search, and every accepted pair is verified on the dense grid. A step
that fails shrinks the trust region (a larger step penalty).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from cdsp.certificates.region import Box
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import SolverError
from cdsp.learn.constant_metric.ipopt import WALL_TIME_STATUS
from cdsp.learn.options import StateDependentOptions
from cdsp.learn.state_dependent import convex_step
from cdsp.learn.state_dependent.candidate import StateDependentCandidate, certificate
from cdsp.learn.state_dependent.training import (
    corrective_samples,
    metric_mixture,
    training_states,
)


@dataclasses.dataclass
class ConvexBase:
    """The start of the convex scheme: a certified constant-metric field (possibly with a background component)."""

    label: str
    mixture: GaussianMixture
    a: np.ndarray
    metric: np.ndarray


def with_background(base, box: Box, gamma: float, options: StateDependentOptions) -> ConvexBase:
    """``base`` with one broad component at the goal (see ``background_prior``), still certified by its M.

    The new component has ``A = -c gamma I`` (c = ``background_rate`` > 1/2):
    ``A^T M + M A + gamma M = (1 - 2 c) gamma M < 0`` for every M, so the constant-metric
    certificate of the base carries over unchanged.
    """
    mixture, d = base.mixture, base.mixture.dim
    if options.background_prior <= 0:
        return ConvexBase(base.label, mixture, base.a, base.metric)
    p = min(options.background_prior, 0.5)
    sigma = options.background_scale * float(np.max(box.size))
    augmented = GaussianMixture(np.append((1 - p) * mixture.priors, p), np.vstack([mixture.means, np.zeros((1, d))]),
                                np.concatenate([mixture.covariances, sigma**2 * np.eye(d)[None]]))  # fmt: skip
    a = np.concatenate([base.a, -options.background_rate * gamma * np.eye(d)[None]])
    return ConvexBase(f"{base.label} + background", augmented, a, base.metric)


def convex_candidates(base: ConvexBase, z, v, box: Box, gamma: float, options: StateDependentOptions, seed: int,
                      log=lambda message: None) -> tuple[list[StateDependentCandidate], dict[str, Any]]:  # fmt: skip
    """Convex steps in A_k and M_j together from the certified constant-metric base.

    Each step (:func:`cdsp.learn.state_dependent.convex_step.joint_step`) minimises the
    reproduction-aware least-squares objective (:func:`~cdsp.learn.state_dependent.training.corrective_samples`)
    plus a step penalty, subject to the condition *linearised* at the current pair, with cushion
    ``field_margin``, at the sample states. The exact condition is then evaluated on the sample
    and the pool: a step that meets it (``<= -margin / 2`` on the pool) is accepted and the
    penalty halved; otherwise it is rejected and the penalty raised x4 (a trust region).
    Violating pool states join the sample. Every accepted pair is verified on the dense grid,
    which no step saw; all that pass are returned (at most ``convex_steps`` accepted steps and
    ``max_solves`` solves).

    Returns:
        (candidates that passed the dense check, stage record).

    Raises:
        SolverError: the scheme ran past its ``convex_seconds`` safety stop.
    """
    started = _now()
    mixture = base.mixture
    weights = metric_mixture(mixture, options.metric_bandwidth)
    zc, vc = corrective_samples(z, v, options, seed)
    fixed, pool = training_states(z, box, options, seed)
    sample, a = fixed, base.a
    metrics = np.repeat(base.metric[None], mixture.n_components, axis=0)
    metrics = metrics * (mixture.n_components * z.shape[1] / np.trace(metrics, axis1=1, axis2=2).sum())
    record: dict[str, Any] = {"problem": "convex sequential", "base": base.label, "rounds": [], "status": "none",
                              "iterations": 0}  # fmt: skip
    found: list[StateDependentCandidate] = []
    weight, accepted = options.step_weight, 0
    least_squares = convex_step.least_squares_terms(zc, vc, mixture)
    pool_condition = convex_step.ConditionEvaluator(pool, mixture, weights)
    gram, cross = least_squares
    objective = lambda a_: float(a_.ravel() @ gram @ a_.ravel() - 2 * cross @ a_.ravel())  # (+ const)
    while accepted < options.convex_steps and record["iterations"] < options.max_solves:
        _stop_at_the_safety_limit(started, record["iterations"], options)
        a_new, m_new, status, seconds = convex_step.joint_step(
            least_squares, sample, mixture, weights, a, metrics, gamma, margin=options.field_margin,
            step_weight=weight, min_eigenvalue=options.min_metric_eigenvalue, ridge=options.field_ridge)  # fmt: skip
        record["iterations"] += 1
        entry: dict[str, Any] = {"step_weight": weight, "status": status, "seconds": seconds}
        record["rounds"].append(entry)
        if a_new is None:
            weight *= 4.0
            continue
        a_new, m_new, max_eig, fraction, new_states = _backtrack(a, metrics, a_new, m_new, sample, pool, pool_condition,
                                                                 mixture, weights, gamma, options)  # fmt: skip
        entry.update(max_eig=max_eig, fraction=fraction)
        sample = np.vstack([sample, new_states])
        if max_eig > -0.5 * options.margin:
            weight *= 4.0
            entry["accepted"] = False
            continue
        check = certificate(mixture, a_new, weights, m_new, gamma, box, options)
        entry.update(margin=check["margin"], passed=bool(check["margin"] < 0), accepted=bool(check["margin"] < 0))
        if not entry["passed"]:  # refused by the grid check: a smaller step from the same pair
            weight *= 4.0
            continue
        a, metrics, accepted = a_new, m_new, accepted + 1
        weight = weight / 2.0 if fraction == 1.0 else weight * (2.0 if fraction < 0.5 else 1.0)
        entry["objective"] = objective(a)
        found.append(StateDependentCandidate(f"convex step {accepted} from {base.label}", mixture, a, weights,
                                             metrics, check, status, record["iterations"], _now() - started))  # fmt: skip
    record["status"] = "certified" if found else "none certified"
    record["seconds"] = _now() - started
    log(f"convex sequential from {base.label}: {len(found)} certified of {accepted} accepted steps, "
        f"{record['iterations']} solves ({record['seconds']:.2f} s)")  # fmt: skip
    return found, record


def _backtrack(a, metrics, a_new, m_new, sample, pool, pool_condition, mixture, weights, gamma,
               options: StateDependentOptions):  # fmt: skip
    """Backtracking along the step: the exact condition on the sample and the pool at fractions 1, 1/2, 1/4.

    Returns:
        (A, M_j at the last fraction tried, the largest eigenvalue there, that fraction, the
        pool states the full step violates by more than ``-field_margin``: at most
        ``spare_points``, at least one, which join the sample).
    """
    exchange = max(options.spare_points, 1)
    new_states = pool[:0]
    sample_condition = convex_step.ConditionEvaluator(sample, mixture, weights)
    for fraction in (1.0, 0.5, 0.25):
        a_try, m_try = a + fraction * (a_new - a), metrics + fraction * (m_new - metrics)
        pool_eig = pool_condition.max_eigenvalues(a_try, m_try, gamma)
        eig = np.concatenate([sample_condition.max_eigenvalues(a_try, m_try, gamma), pool_eig])
        if eig.max() <= -0.5 * options.margin:
            break
        if fraction == 1.0:  # the full step's violators join the sample
            bad = np.argsort(pool_eig)[::-1][:exchange]
            new_states = pool[bad[pool_eig[bad] > -options.field_margin]]
    return a_try, m_try, float(eig.max()), fraction, new_states


def _stop_at_the_safety_limit(started: float, solves: int, options: StateDependentOptions) -> None:
    """SolverError once the scheme has run past ``convex_seconds``: never a shorter, machine-dependent result."""
    if _now() - started > options.convex_seconds:
        raise SolverError(
            f"the cdsp-sd convex scheme stopped at its safety time limit of {options.convex_seconds:g} s after "
            f"{solves} of at most {options.max_solves} solves: the machine is far slower or busier "
            "than this fit needs; the fit is refused rather than returning a different, time-limited result "
            "(sd_options convex_seconds= raises the limit)",
            status=WALL_TIME_STATUS, iterations=solves,
        )  # fmt: skip


def _now() -> float:
    return time.perf_counter()
