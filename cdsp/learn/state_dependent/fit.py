"""Fitting ``cdsp-sd``: the constant-metric candidates, then the convex scheme, each verified on the region.

The candidates compete after the dense check of the pointwise condition on the region's grid
(:func:`~cdsp.learn.state_dependent.candidate.certificate`): every constant-metric candidate of
:mod:`cdsp.learn.constant_metric.search` as a state-dependent model (all M_j equal), and
every certified step of the convex scheme (:mod:`cdsp.learn.state_dependent.convex_scheme`)
from the best of them. Of those that pass and fit the velocities better than the linear
baseline, the one whose reproductions sweep the least error area is returned, with its
certified region.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp.certificates.region import CertifiedRegion
from cdsp.exceptions import CertificateError
from cdsp.learn.constant_metric.search import constant_metric_candidates
from cdsp.learn.options import FitOptions, StateDependentOptions
from cdsp.learn.record import FitRecord
from cdsp.learn.scoring import (
    MixtureField,
    reproduction_sea,
    velocity_mse,
    worse_than_baseline,
)
from cdsp.learn.state_dependent.candidate import StateDependentCandidate, certificate
from cdsp.learn.state_dependent.convex_scheme import convex_candidates, with_background
from cdsp.learn.state_dependent.training import metric_mixture
from cdsp.learn.training_data import TrainingData
from cdsp.primitives.state_dependent import StateDependentPrimitive


def fit_state_dependent(data: TrainingData, options: FitOptions, record: FitRecord) -> StateDependentPrimitive:
    """A position primitive with a state-dependent metric, certified on ``options.region``.

    Raises:
        SolverError, FitError: as :func:`~cdsp.learn.constant_metric.search.constant_metric_candidates`;
            FitError also when every candidate that passes the check is worse than the baseline.
        CertificateError: no constant-metric candidate to start from, or no candidate passes
            the dense check.
    """
    search = constant_metric_candidates(data, options, record, True, "cdsp")
    sd, box, info = options.state_dependent, options.region, record.info
    scaled_box = box.scaled(data.goal, data.length)
    info["hyper_parameters"]["state_dependent"] = dataclasses.asdict(sd)
    info["hyper_parameters"]["region"] = box.to_dict()
    if not search.feasible:  # not even a constant metric: nothing to start from
        chosen = min(search.candidates, key=lambda c: c.worst)
        raise CertificateError(
            f"the cdsp-sd fit found no constant-metric candidate to start from: largest LMI eigenvalue "
            f"{chosen.worst:.3g} (must be < 0); solver status {chosen.status}. The model is refused.",
            status=chosen.status, worst_eigenvalue=float(chosen.worst),
        )  # fmt: skip
    bases = sorted(search.feasible, key=lambda c: c.reproduction_sea)
    sd_candidates, sd_stages = state_dependent_candidates(bases, data.z, data.v, scaled_box, options.solver.gamma,
                                                          sd, options.em.seed, log=record.log)  # fmt: skip
    stages = search.stages + sd_stages
    solve_s = search.solve_s + sum(s["seconds"] for s in sd_stages)
    chosen, (sea, mse) = _select(sd_candidates, bases, data, stages)
    check = chosen.verification
    fit_s = record.elapsed()
    region = CertifiedRegion(box=box, goal=data.goal, level=check["level"] * data.length**2, margin=check["margin"],
                             per_axis=check["per_axis"], lipschitz_margin=check["lipschitz_margin"])  # fmt: skip
    info.update(
        n_components=chosen.mixture.n_components, selected=chosen.label, solver_status=chosen.status,
        iterations=sum(int(s.get("iterations", 0)) for s in stages), solve_s=solve_s, fit_s=fit_s, stages=stages,
        velocity_mse_scaled=mse, reproduction_sea_scaled=sea,
        state_dependent=not chosen.label.endswith("(constant M)"), certified_margin=check["margin"],
        lipschitz_margin=check["lipschitz_margin"], certified_level=region.level, certified_box=box.to_dict(),
        n_checked=check["n_checked"], n_refused=sum(not c.passed for c in sd_candidates),
    )  # fmt: skip
    record.log(f"selected {chosen.label}: certified margin {check['margin']:.3g} on {check['n_checked']} grid "
               f"states of {box}, level {region.level:.4g}, fit {fit_s:.2f} s")  # fmt: skip
    return StateDependentPrimitive(mixture=chosen.mixture, a=chosen.a, metric_mixture=chosen.metric_mixture,
                                   metrics=chosen.metrics, gamma=options.solver.gamma, region=region, info=info,
                                   **data.scales)  # fmt: skip


def _select(sd_candidates: list[StateDependentCandidate], bases, data: TrainingData, stages):
    """The passing candidate, better than the baseline, with the least reproduction error; and its (SEA, MSE).

    A constant-metric candidate keeps the reproduction error it was scored with; the others are
    scored here, on the mixture field itself (their certificate is the dense check).
    """
    by_label = {f"{c.label} (constant M)": c for c in bases}
    scores = {}
    for cand in sd_candidates:
        if cand.passed:
            base = by_label.get(cand.label)
            field = MixtureField(cand.mixture, cand.a)
            scores[cand.label] = (base.reproduction_sea if base is not None else reproduction_sea(field, data.paths, data.dts),
                                  velocity_mse(field, data.z, data.v))  # fmt: skip
    passed = [c for c in sd_candidates if c.passed]
    if not passed:
        raise refuse(sd_candidates, str(stages[-1].get("status", "?")))
    if not any(scores[c.label][1] <= data.baseline for c in passed):
        raise worse_than_baseline("cdsp-sd", min(scores[c.label][1] for c in passed), data.baseline)
    passed = [c for c in passed if scores[c.label][1] <= data.baseline]
    chosen = min(passed, key=lambda c: scores[c.label][0])
    return chosen, scores[chosen.label]


def state_dependent_candidates(
    bases: Sequence[Any], z, v, box, gamma: float, options: StateDependentOptions, seed: int,
    log=lambda message: None,
) -> tuple[list[StateDependentCandidate], list[dict[str, Any]]]:
    """Verified candidates: each base as a constant metric, and the convex scheme's from the first base.

    Args:
        bases: constant-metric candidates (``label``, ``mixture``, ``a``, ``metric``,
            ``status``, ``iterations``), best reproduction first.
        box: the region in scaled, goal-centred coordinates.

    Returns:
        (candidates, stage records); each candidate carries its verification.
    """
    candidates, stages = [], []
    for base in bases:
        k = base.mixture.n_components
        weights = metric_mixture(base.mixture, options.metric_bandwidth)
        constant = np.repeat(base.metric[None], k, axis=0)
        check = certificate(base.mixture, base.a, weights, constant, gamma, box, options)
        candidates.append(StateDependentCandidate(f"{base.label} (constant M)", base.mixture, base.a, weights,
                                                  constant, check, base.status, base.iterations, 0.0))  # fmt: skip
    if options.convex_steps and bases:
        found, record = convex_candidates(with_background(bases[0], box, gamma, options), z, v, box, gamma, options,
                                          seed, log)  # fmt: skip
        candidates.extend(found)
        stages.append(record)
    return candidates, stages


def refuse(candidates: Sequence[StateDependentCandidate], status: str) -> CertificateError:
    """The error raised when no candidate passes the dense check."""
    worst = min((c.verification["margin"] for c in candidates), default=np.inf)
    return CertificateError(
        f"the cdsp-sd fit violates its pointwise contraction condition on the check set: the least "
        f"violating candidate has largest eigenvalue {worst:.3g} of J^T M + M J + Mdot + gamma M "
        f"(must be < 0); solver status {status}. The model is refused.",
        status=status,
        worst_eigenvalue=float(worst),
    )
