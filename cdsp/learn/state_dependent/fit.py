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

from cdsp.certificates.contraction import (
    generalised_squared_distance,
    lmi_max_eigenvalue,
)
from cdsp.certificates.region import Box, CertifiedRegion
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
from cdsp.learn.state_dependent.candidate import StateDependentCandidate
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
    starts = np.array([path[0] for path in data.paths])
    tight = _tight_box(data, sd.tight_region_margin, scaled_box)
    seas: dict[str, float] = {}  # reproduction SEA per candidate label: scored once, by _any_better or _select
    if sd.convex_steps and tight is not None and not _any_better(sd_candidates, bases, data, starts, seas):
        record.log(f"no convex step on the region beats the constant metric with every start inside: the convex "
                   f"scheme again on the tight box (the demonstrations' box + {sd.tight_region_margin:g} per side)")
        half = dataclasses.replace(sd, max_solves=max(1, sd.max_solves // 2))  # the second pass: half the budget
        found, tight_record = convex_candidates(with_background(bases[0], tight, options.solver.gamma, half), data.z,
                                                data.v, tight, options.solver.gamma, half, options.em.seed, record.log)  # fmt: skip
        for cand in found:
            cand.label += " (tight box)"
        sd_candidates += found
        sd_stages.append({**tight_record, "box": "tight"})
    stages = search.stages + sd_stages
    solve_s = search.solve_s + sum(s["seconds"] for s in sd_stages)
    chosen, (sea, mse), selection = _select(sd_candidates, bases, data, stages, starts, seas)
    check = chosen.verification
    fit_s = record.elapsed()
    scope = check.get("scope", "box")
    level = np.inf if scope == "global" else check["level"] * data.length**2
    chosen_box = box  # the region, or the tight box of the second pass (in data units)
    if check["box"] != scaled_box.to_dict():
        tight_box = Box.from_value(check["box"])
        chosen_box = Box(tight_box.lower * data.length + data.goal, tight_box.upper * data.length + data.goal)
    region = CertifiedRegion(box=chosen_box, goal=data.goal, level=level, margin=check["margin"], per_axis=check["per_axis"],
                             lipschitz_margin=check["lipschitz_margin"], scope=scope)  # fmt: skip
    inside = int(np.sum(starts_inside(chosen, starts)))
    info.update(
        n_components=chosen.mixture.n_components, selected=chosen.label, solver_status=chosen.status,
        iterations=sum(int(s.get("iterations", 0)) for s in stages), solve_s=solve_s, fit_s=fit_s, stages=stages,
        velocity_mse_scaled=mse, reproduction_sea_scaled=sea,
        state_dependent=not chosen.label.endswith("(constant M)"), certified_margin=check["margin"],
        lipschitz_margin=check["lipschitz_margin"], certified_level=None if region.is_global else region.level,
        certified_box=chosen_box.to_dict(), certified_scope=scope, certified_region=region.describe(),
        starts_in_region=inside, n_starts=len(starts),
        n_checked=check["n_checked"], n_refused=sum(not c.passed for c in sd_candidates), selection=selection,
    )  # fmt: skip
    record.log(f"{selection['state_dependent_passed']} state-dependent candidates pass the dense check, "
               f"{selection['state_dependent_hold_starts']} of them hold every demonstration start in their region")
    record.log(f"selected {chosen.label}: certified region {region.describe()}; {inside} of {len(starts)} "
               f"demonstration starts inside; fit {fit_s:.2f} s")  # fmt: skip
    return StateDependentPrimitive(mixture=chosen.mixture, a=chosen.a, metric_mixture=chosen.metric_mixture,
                                   metrics=chosen.metrics, gamma=options.solver.gamma, region=region, info=info,
                                   **data.scales)  # fmt: skip


def starts_inside(candidate: StateDependentCandidate, starts: np.ndarray) -> np.ndarray:
    """Which demonstration starts (scaled, goal-centred) lie in the candidate's certified region (its box and sublevel)."""
    check = candidate.verification
    if check.get("scope") == "global":
        return np.ones(len(starts), dtype=bool)
    v = generalised_squared_distance(starts, candidate.metric_mixture, candidate.metrics)
    return Box.from_value(check["box"]).contains(starts) & (v <= check["level"])


def _tight_box(data: TrainingData, margin: float, region: Box) -> Box | None:
    """The demonstrations' bounding box (goal included) + ``margin`` per side, scaled; None if 0 or not inside ``region``."""
    if margin <= 0:
        return None
    tight = Box.around(np.vstack(data.paths + [np.zeros((1, data.dim))]), margin)
    inside = np.all(tight.lower >= region.lower) and np.all(tight.upper <= region.upper)
    smaller = np.any(tight.lower > region.lower) or np.any(tight.upper < region.upper)
    return tight if inside and smaller else None


def _candidate_sea(cand: StateDependentCandidate, by_label: dict, data: TrainingData, seas: dict[str, float]) -> float:
    """The candidate's reproduction SEA: a constant-metric one's as it was scored, the others' scored once here."""
    if cand.label not in seas:
        base = by_label.get(cand.label)
        seas[cand.label] = (base.reproduction_sea if base is not None
                            else reproduction_sea(MixtureField(cand.mixture, cand.a), data.paths, data.dts))  # fmt: skip
    return seas[cand.label]


def _any_better(sd_candidates, bases, data: TrainingData, starts: np.ndarray, seas: dict[str, float]) -> bool:
    """Whether a state-dependent candidate passes, holds every start and reproduces better than every base."""
    by_label = {f"{c.label} (constant M)": c for c in bases}
    best = min(c.reproduction_sea for c in bases)
    return any(c.passed and c.label not in by_label and starts_inside(c, starts).all()
               and _candidate_sea(c, by_label, data, seas) < best for c in sd_candidates)  # fmt: skip


def _select(sd_candidates: list[StateDependentCandidate], bases, data: TrainingData, stages, starts, seas: dict[str, float]):
    """The passing candidate whose region holds every start, better than the baseline, with the least reproduction error.

    A constant-metric candidate keeps the reproduction error it was scored with (and its region
    is global); the others are scored here, on the mixture field itself (their certificate is
    the dense check), if their certified region holds every demonstration start.

    Returns:
        (candidate, (SEA, MSE), what the selection found for the model's info).

    Raises:
        CertificateError: no candidate passes the check, or none holds every start.
        FitError: every remaining candidate fits worse than the linear baseline.
    """
    by_label = {f"{c.label} (constant M)": c for c in bases}
    passed = [c for c in sd_candidates if c.passed]
    if not passed:
        raise refuse(sd_candidates, str(stages[-1].get("status", "?")))
    inside = {c.label: starts_inside(c, starts) for c in passed}
    holding = [c for c in passed if inside[c.label].all()]
    if not holding:
        raise refuse_starts(passed, inside)
    scores = {}
    for cand in holding:
        scores[cand.label] = (_candidate_sea(cand, by_label, data, seas),
                              velocity_mse(MixtureField(cand.mixture, cand.a), data.z, data.v))  # fmt: skip
    if not any(scores[c.label][1] <= data.baseline for c in holding):
        raise worse_than_baseline("cdsp-sd", min(scores[c.label][1] for c in holding), data.baseline)
    holding = [c for c in holding if scores[c.label][1] <= data.baseline]
    chosen = min(holding, key=lambda c: scores[c.label][0])
    state_dependent = [c for c in sd_candidates if c.label not in by_label]
    selection = {
        "state_dependent_candidates": len(state_dependent),
        "state_dependent_passed": sum(c.passed for c in state_dependent),
        "state_dependent_hold_starts": sum(c.label in inside and bool(inside[c.label].all()) for c in state_dependent),
        "best_state_dependent_sea_scaled": min((scores[c.label][0] for c in holding if c.label not in by_label),
                                               default=None),
        "best_constant_sea_scaled": min((scores[c.label][0] for c in holding if c.label in by_label), default=None),
    }  # fmt: skip
    return chosen, scores[chosen.label], selection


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
        check = global_certificate(base.a, base.metric, gamma, box, options)
        candidates.append(StateDependentCandidate(f"{base.label} (constant M)", base.mixture, base.a, weights,
                                                  constant, check, base.status, base.iterations, 0.0))  # fmt: skip
    if options.convex_steps and bases:
        found, record = convex_candidates(with_background(bases[0], box, gamma, options), z, v, box, gamma, options,
                                          seed, log)  # fmt: skip
        candidates.extend(found)
        stages.append(record)
    return candidates, stages


def global_certificate(a, metric, gamma: float, box, options: StateDependentOptions) -> dict[str, Any]:
    """A constant-metric candidate's verification: its LMIs, which certify all of R^d (a global region).

    Every M_j is M, so Mdot = 0 and the pointwise condition's matrix is a convex combination of
    the LMI matrices ``A_k^T M + M A_k + gamma M`` at every state: their largest eigenvalue
    bounds it everywhere, with no grid (and no Lipschitz estimate) needed.
    """
    worst = lmi_max_eigenvalue(a, metric, gamma)
    return {"margin": worst, "lipschitz_margin": worst, "level": np.inf, "per_axis": int(options.check_per_axis),
            "n_checked": 0, "scope": "global", "exit_fraction": 0.0, "box": box.to_dict()}  # fmt: skip


def refuse_starts(passed: Sequence[StateDependentCandidate], inside: dict[str, np.ndarray]) -> CertificateError:
    """The error raised when every candidate that passes the check misses a demonstration start."""
    best = max(passed, key=lambda c: int(inside[c.label].sum()))
    held = inside[best.label]
    missing = np.flatnonzero(~held).tolist()
    return CertificateError(
        f"the cdsp-sd fit found no candidate whose certified region contains every demonstration start: the best, "
        f"{best.label}, holds {int(held.sum())} of {len(held)} (demonstration(s) {missing} start outside); "
        "a larger region box (region=, or sd_options region_margin=) may hold them. The model is refused.",
        status=str(best.status), worst_eigenvalue=float(best.verification["margin"]),
    )  # fmt: skip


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
