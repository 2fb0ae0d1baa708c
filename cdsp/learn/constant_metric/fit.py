"""Fitting ``cdsp`` (a learned metric M) and ``seds`` (M = I): the candidates, the selection, the check.

Of the candidates that compete (:mod:`cdsp.learn.constant_metric.search`), the one whose Euler
reproductions from the training demonstrations' starts sweep the least error area is
returned. The guarantee is checked, not assumed: the largest eigenvalue of
``A_k^T M + M A_k + gamma M`` over k must be negative; with no candidate competing the least
violating one goes to the check, which refuses it with
:class:`~cdsp.exceptions.CertificateError`, and no model is returned.
"""

from __future__ import annotations

import numpy as np

from cdsp.certificates.contraction import is_positive_definite, lmi_max_eigenvalue
from cdsp.exceptions import CertificateError
from cdsp.learn.constant_metric.candidate import Candidate
from cdsp.learn.constant_metric.search import constant_metric_candidates
from cdsp.learn.constant_metric.shooting import refit_trajectories
from cdsp.learn.options import ConstantMetricOptions, FitOptions
from cdsp.learn.record import FitRecord
from cdsp.learn.training_data import TrainingData
from cdsp.primitives.position import PositionPrimitive


def fit_constant_metric(data: TrainingData, options: FitOptions, record: FitRecord, *,
                        learn_metric: bool) -> PositionPrimitive:  # fmt: skip
    """A certified position primitive: M learned (``cdsp``) or the identity (``seds``).

    Raises:
        SolverError, FitError: as :func:`constant_metric_candidates`.
        CertificateError: no candidate passes the contraction check.
    """
    search = constant_metric_candidates(data, options, record, learn_metric, options.method)
    feasible, candidates, stages = search.feasible, search.candidates, search.stages
    # With no feasible candidate, the least violating one goes to the check, which refuses it.
    chosen = min(feasible, key=lambda c: c.reproduction_sea) if feasible else min(candidates, key=lambda c: c.worst)
    fit_s = record.elapsed()
    record.info.update(n_components=chosen.mixture.n_components, selected=chosen.label, solver_status=chosen.status,
                       iterations=sum(int(s.get("iterations", 0)) for s in stages), solve_s=search.solve_s,
                       fit_s=fit_s, stages=stages, velocity_mse_scaled=chosen.mse,
                       reproduction_sea_scaled=chosen.reproduction_sea, lmi_max_eig=chosen.worst)  # fmt: skip
    record.log(f"selected {chosen.label}: solver status {chosen.status} (its final solve, the regression problem), "
               f"lmi max eig {chosen.worst:.3g}, fit {fit_s:.2f} s")
    return certified_primitive(mixture=chosen.mixture, a=chosen.a, metric=chosen.metric, gamma=options.solver.gamma,
                               method=options.method, info=record.info, **data.scales)  # fmt: skip


def certified_primitive(*, mixture, a, metric, gamma, method, info, goal, length_scale, time_scale) -> PositionPrimitive:
    """Build the primitive only if ``A_k^T M + M A_k + gamma M < 0`` holds numerically for all k.

    Raises:
        CertificateError: carrying the solver status and the worst eigenvalue.
    """
    worst = lmi_max_eigenvalue(a, metric, gamma)
    if not (np.isfinite(worst) and worst < 0 and is_positive_definite(metric)):
        raise CertificateError(
            f"the {method} fit violates its contraction conditions: largest eigenvalue of "
            f"A_k^T M + M A_k + gamma M is {worst:.3g} (must be < 0) or M is not positive definite; "
            f"solver status {info.get('solver_status', '?')}. The model is refused.",
            status=str(info.get("solver_status", "?")),
            worst_eigenvalue=float(worst),
        )
    return PositionPrimitive(
        mixture=mixture, a=a, metric=metric, gamma=gamma, method=method, info=info,
        goal=goal, length_scale=length_scale, time_scale=time_scale,
    )


def refit_primitive(primitive, data: TrainingData, options: ConstantMetricOptions, method: str, log) -> PositionPrimitive | None:
    """A certified constant-metric primitive refitted by the trajectory problem (its mixture kept), or None.

    None when the problem fails, the result does not pass the whole certificate check, fits the
    velocities worse than the linear baseline, or reproduces the training paths no better than
    ``primitive`` (``log`` says which).
    """
    base = Candidate("plain", primitive.mixture, primitive.a, primitive.metric,
                     lmi_max_eigenvalue(primitive.a, primitive.metric, options.gamma), "", 0)  # fmt: skip
    base.score(data, options.gamma, method)
    cand, entry = refit_trajectories(base, data, True, options)
    if cand is None:
        log(f"trajectory problem: {entry.get('error')}; the plain field only")
        return None
    cand.score(data, options.gamma, method)
    cand.compare_with_baseline(entry, data.baseline)
    if not cand.certifiable or cand.worse_than_baseline or not cand.reproduction_sea < base.reproduction_sea:
        log(f"trajectory problem: {entry.get('refused', 'no better reproduction')}; the plain field only")
        return None
    log(f"trajectory problem ({entry['n_nodes']} nodes, {entry['iterations']} it, {entry['seconds']:.2f} s): "
        f"reproduction SEA {base.reproduction_sea:.4g} -> {cand.reproduction_sea:.4g}")
    info = {**primitive.info, "selected": cand.label, "lmi_max_eig": cand.worst, "velocity_mse_scaled": cand.mse,
            "reproduction_sea_scaled": cand.reproduction_sea,
            "trajectory_refit": {k: v for k, v in entry.items() if k != "problem"}}  # fmt: skip
    return certified_primitive(mixture=cand.mixture, a=cand.a, metric=cand.metric, gamma=options.gamma, method=method,
                               info=info, goal=primitive.goal, length_scale=primitive.length_scale,
                               time_scale=primitive.time_scale)  # fmt: skip
