"""The constant-metric candidates: one per K (EM, then the regression problem), then the joint refinement.

1. EM on [z; zdot] (:mod:`cdsp.learn.em`), for each K in the options.
2. The regression problem (mixture fixed, A_k and M free) from a feasible start (EM's A_k
   shifted until sym(A_k) <= -(gamma/2) I, which satisfies the LMIs for M = I).
3. The joint problem (priors, means, covariances, A_k, M) warm-started from the best
   candidate of step 2, on a subsample, capped in iterations; then the regression problem
   once more for the refined mixture, which restores the LMIs to full accuracy.

A candidate competes only if its final solve converged and it passes the certificate check
and fits the training velocities better than the linear field ``-c z``; the others are
recorded in the stages and skipped.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.exceptions import SolverError
from cdsp.learn.constant_metric.candidate import Candidate
from cdsp.learn.constant_metric.ipopt import WALL_TIME_STATUS
from cdsp.learn.constant_metric.shooting import refit_trajectories
from cdsp.learn.constant_metric.solve import feasible_start, refine, solve_regression
from cdsp.learn.em import fit_joint_mixture
from cdsp.learn.options import DEFAULT_GAMMA, FitOptions
from cdsp.learn.record import FitRecord
from cdsp.learn.scoring import worse_than_baseline
from cdsp.learn.training_data import TrainingData, even_subsample


@dataclasses.dataclass
class CandidateSearch:
    """What the search found.

    Attributes:
        candidates: every candidate that was solved (certified or not).
        feasible: those that compete: certifiable and better than the baseline, in the order found.
        stages: one record per solve (the model's ``info["stages"]``).
        solve_s: seconds spent in the solvers.
    """

    candidates: list[Candidate]
    feasible: list[Candidate]
    stages: list[dict[str, Any]]
    solve_s: float


def constant_metric_candidates(data: TrainingData, options: FitOptions, record: FitRecord, learn_metric: bool,
                               check_method: str) -> CandidateSearch:  # fmt: skip
    """Steps 1-3 (module docstring); every candidate scored by ``check_method``'s certificate check.

    Raises:
        SolverError: the regression problem converged for no K (the message names each K's
            status), or a solve hit its wall-clock safety stop.
        FitError: every certified candidate fits the velocities worse than the linear baseline.
    """
    search = CandidateSearch([], [], [], 0.0)
    em_index = even_subsample(len(data.z), options.em.samples)
    k_candidates = options.em.n_components
    for number, kc in enumerate(k_candidates, start=1):
        joint = fit_joint_mixture(data.z[em_index], data.v[em_index], kc, seed=options.em.seed)
        _add_regression_candidate(search, joint, f"({number}/{len(k_candidates)})", data, options, record,
                                  learn_metric, check_method)  # fmt: skip
    if not search.candidates:
        failures = "; ".join(f"K={st['n_components']}: {st['status']} after {st['iterations']} iterations"
                             for st in search.stages)  # fmt: skip
        raise SolverError(
            f"the {options.method} fit is refused: IPOPT did not converge on the regression problem for any "
            f"candidate K ({failures}). A large contraction rate makes the problem hard to solve: try a smaller "
            f"gamma (gamma= in cdsp.fit, --gamma on the command line; now {options.solver.gamma:g}, default "
            f"{DEFAULT_GAMMA:g}) or a larger max_iter= (now {options.solver.max_iter})",
            status=str(search.stages[-1]["status"]), iterations=int(search.stages[-1]["iterations"]),
        )  # fmt: skip
    search.feasible = [c for c in search.candidates if c.certifiable and not c.worse_than_baseline]
    if options.solver.refine and search.feasible:
        _add_refined_candidate(search, data, options, record, learn_metric, check_method)
    if options.solver.trajectory_weight > 0 and search.feasible:
        _add_trajectory_candidate(search, data, options, record, learn_metric, check_method)
    if not search.feasible and any(c.certifiable for c in search.candidates):  # certified, but all worse than the baseline
        best = min((c for c in search.candidates if c.certifiable), key=lambda c: c.mse)
        raise worse_than_baseline(options.method, best.mse, data.baseline)
    return search


def _add_regression_candidate(search: CandidateSearch, joint, position: str, data: TrainingData, options: FitOptions,
                              record: FitRecord, learn_metric: bool, check_method: str) -> None:  # fmt: skip
    """Step 2 for one EM mixture: solve, score and record it (a failing K is recorded and skipped)."""
    solver, log = options.solver, record.log
    mixture = joint.position_marginal()
    a_em, _ = joint.regression()
    a0 = feasible_start(a_em, solver.gamma, solver.margin)
    try:
        result, a, metric, _ = solve_regression(mixture, a0, np.eye(data.dim), data.z, data.v, learn_metric, solver)
    except SolverError as exc:  # one K failing must not lose the others: recorded, skipped
        if exc.status == WALL_TIME_STATUS:  # a safety stop ends the fit: skipping would change the result
            raise
        search.stages.append({"problem": "regression", "n_components": mixture.n_components, "status": exc.status,
                              "iterations": exc.iterations, "error": str(exc)})  # fmt: skip
        log(f"K={mixture.n_components} {position}: {exc}; candidate skipped")
        return
    search.solve_s += result.seconds
    cand = Candidate(f"regression K={mixture.n_components}", mixture, a, metric,
                     lmi_max_eigenvalue(a, metric, solver.gamma), result.status, result.iterations)  # fmt: skip
    cand.score(data, solver.gamma, check_method)
    search.candidates.append(cand)
    search.stages.append({"problem": "regression", "n_components": mixture.n_components, "status": result.status,
                          "iterations": result.iterations, "stalled": result.stalled, "seconds": result.seconds,
                          "velocity_mse_scaled": cand.mse,
                          "lmi_max_eig": cand.worst, "reproduction_sea_scaled": cand.reproduction_sea})  # fmt: skip
    cand.compare_with_baseline(search.stages[-1], data.baseline)
    log(f"K={mixture.n_components} {position}: EM + regression problem {result.status} in "
        f"{result.iterations} it ({result.seconds:.2f} s), lmi max eig {cand.worst:.2g}, reproduction SEA "
        f"{cand.reproduction_sea:.4g}" + ("; worse than the baseline, skipped" if cand.worse_than_baseline else ""))  # fmt: skip


def _compete(search: CandidateSearch, cand: Candidate | None, entry: dict[str, Any], data: TrainingData,
             options: FitOptions, check_method: str) -> None:  # fmt: skip
    """Record a solve's stage; its candidate (if any, with negative LMIs) scored, and competing when it passes."""
    search.solve_s += entry["seconds"]
    if cand is not None and cand.worst < 0:
        cand.score(data, options.solver.gamma, check_method)
        entry.update(velocity_mse_scaled=cand.mse, reproduction_sea_scaled=cand.reproduction_sea)
        cand.compare_with_baseline(entry, data.baseline)
        search.candidates.append(cand)
        if cand.certifiable and not cand.worse_than_baseline:
            search.feasible.append(cand)
    search.stages.append(entry)


def _add_trajectory_candidate(search: CandidateSearch, data: TrainingData, options: FitOptions, record: FitRecord,
                              learn_metric: bool, check_method: str) -> None:  # fmt: skip
    """Step 4: the trajectory problem from the feasible candidate that reproduces best (its mixture kept)."""
    base = min(search.feasible, key=lambda c: c.reproduction_sea)
    cand, entry = refit_trajectories(base, data, learn_metric, options.solver)
    _compete(search, cand, entry, data, options, check_method)
    record.log(f"trajectory problem K={entry['n_components']} (from {base.label}, {entry['n_nodes']} nodes): "
               f"{entry['status']} in {entry['iterations']} it ({entry['seconds']:.2f} s), reproduction SEA "
               f"{base.reproduction_sea:.4g} -> {entry.get('reproduction_sea_scaled', float('nan')):.4g}"
               + (f"; skipped: {entry['error']}" if "error" in entry else ""))  # fmt: skip


def _add_refined_candidate(search: CandidateSearch, data: TrainingData, options: FitOptions, record: FitRecord,
                           learn_metric: bool, check_method: str) -> None:  # fmt: skip
    """Step 3: everything free, warm-started from the best feasible candidate."""
    base = min(search.feasible, key=lambda c: c.reproduction_sea)
    record.log(f"joint problem from {base.label} ...")
    cand, entry = refine(base, data.z, data.v, learn_metric, options.solver)
    _compete(search, cand, entry, data, options, check_method)
    polish = "" if "polish_status" not in entry else (f", then regression problem K={entry['n_components']} on the refined "
                                                      f"mixture: {entry['polish_status']} in {entry.get('polish_iterations', '?')} it")
    record.log(f"joint problem K={entry['n_components']} (from {base.label}, capped at {options.solver.refine_iterations} it): "
               f"{entry['status']} in {entry['iterations']} it{polish} ({entry['seconds']:.2f} s), reproduction SEA "
               f"{entry.get('reproduction_sea_scaled', float('nan')):.4g}"
               + (f"; skipped: {entry['error']}" if "error" in entry else ""))  # fmt: skip
