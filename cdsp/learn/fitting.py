"""Fitting a position primitive: EM, then IPOPT under contraction constraints, then the check.

Pipeline of :func:`fit` (all in goal-centred coordinates scaled by L = the largest distance of
a sample to the goal and T = the mean duration):

1. EM on [z; zdot] (scikit-learn), fixed K or K chosen by BIC.
2. ``cdsp``/``seds``: the regression problem (mixture fixed, A_k and M free) from a feasible
   start (EM's A_k shifted until sym(A_k) <= -(gamma/2) I, which satisfies the LMIs for M = I).
3. ``cdsp``/``seds``: the joint problem (priors, means, covariances, A_k, M) warm-started from
   the best candidate of step 2, on a subsample, capped in iterations; then the regression
   problem once more for the refined mixture, which restores the LMIs to full accuracy.
4. The numerical check on every candidate: largest eigenvalue of ``A_k^T M + M A_k + gamma M`` over k must be
   negative. Of the candidates that pass, the one whose Euler reproductions from the training
   demonstrations' starts sweep the least error area is returned; if none passes,
   :class:`~cdsp.exceptions.CertificateError` is raised and no model returned.

``gmr`` stops after step 1: plain Gaussian mixture regression, no guarantee (the baseline
that shows what the constraints cost and buy).

``cdsp-sd`` runs steps 1-3 as ``cdsp``, then the state-dependent stage of
:mod:`cdsp.learn.state_dependent` from the best constant-metric candidate(s); every
candidate is verified on a dense grid over the region box, and the passing one whose
reproductions sweep the least error area is returned as a
:class:`~cdsp.state_dependent_ds.StateDependentPrimitive`.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from cdsp.contraction import is_positive_definite, lmi_max_eigenvalue
from cdsp.demonstration import Demonstration, check_common_goal
from cdsp.ds import METHODS, PositionPrimitive
from cdsp.exceptions import CertificateError, ParameterError, SolverError
from cdsp.gmm import GaussianMixture, fit_joint_mixture
from cdsp.learn import problem as problems
from cdsp.learn import state_dependent
from cdsp.learn.solve import solve_problem
from cdsp.metrics import swept_error_area
from cdsp.region import CertifiedRegion, resolve_region
from cdsp.state_dependent_ds import StateDependentPrimitive

#: Methods :func:`fit` accepts: the position primitive's, and the state-dependent metric.
FIT_METHODS = (*METHODS, "cdsp-sd")

#: Defaults, chosen on the LASA benchmark (see benchmarks/README.md).
DEFAULT_COMPONENTS = (6, 8, 10)
DEFAULT_GAMMA = 1.0  # contraction rate in time scaled by the mean duration
DEFAULT_MARGIN = 1e-4  # LMIs are enforced as <= -margin I, so the check has slack to spare
DEFAULT_EM_SAMPLES = 1000
DEFAULT_REFINE_SAMPLES = 200
DEFAULT_REFINE_ITERATIONS = 25
#: Floor of the position covariances' standard deviations in the joint problem [scaled units].
COVARIANCE_STD_FLOOR = 0.01


def _log(verbose: bool, message: str) -> None:
    if verbose:
        print(f"[cdsp.fit] {message}", file=sys.stderr, flush=True)


def _stack(demos: Sequence[Demonstration]) -> tuple[np.ndarray, np.ndarray]:
    return np.vstack([d.x for d in demos]), np.vstack([d.xdot for d in demos])


def _even_subsample(n: int, m: int) -> np.ndarray:
    if n <= m:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, m).round().astype(int))


def _scaled_field(mixture, a, b=None, metric=None, gamma=None, method="cdsp") -> PositionPrimitive:
    """A candidate's field in the scaled, goal-centred frame (goal 0, L = T = 1)."""
    return PositionPrimitive(goal=np.zeros(mixture.dim), length_scale=1.0, time_scale=1.0, mixture=mixture,
                             a=a, b=b, metric=metric, gamma=gamma, method=method)


def _velocity_mse(field: PositionPrimitive, z: np.ndarray, v: np.ndarray) -> float:
    return float(np.mean(np.sum((field.velocity(z) - v) ** 2, axis=1)))


def _feasible_start(a: np.ndarray, gamma: float, margin: float) -> np.ndarray:
    """Shift each A_k by -c I until sym(A_k) <= -(gamma + margin)/2 I: feasible for M = I."""
    out = a.copy()
    d = a.shape[1]
    for k, a_k in enumerate(a):
        top = np.linalg.eigvalsh(0.5 * (a_k + a_k.T)).max()
        out[k] = a_k - max(0.0, top + 0.5 * (gamma + margin) + 1e-2) * np.eye(d)
    return out


def _validated(demos: Any, align_goals: bool) -> list[Demonstration]:
    # check_common_goal also refuses empty lists, non-Demonstrations and mixed dimensions.
    return check_common_goal([demos] if isinstance(demos, Demonstration) else demos, align=align_goals)


@dataclasses.dataclass
class _Candidate:
    """One solution considered by :func:`fit`: its parameters and how well it reproduces."""

    label: str
    mixture: GaussianMixture
    a: np.ndarray
    metric: np.ndarray
    worst: float
    status: str
    iterations: int
    mse: float = np.inf
    reproduction_sea: float = np.inf

    def score(self, gamma: float, method: str, z, v, z_demos, dts) -> None:
        """Velocity error and reproduction error, only for candidates that pass the LMI check."""
        if self.worst < 0:
            field = _scaled_field(self.mixture, self.a, metric=self.metric, gamma=gamma, method=method)
            self.mse = _velocity_mse(field, z, v)
            self.reproduction_sea = _reproduction_sea(field, z_demos, dts)


def _reproduction_sea(field: PositionPrimitive, z_demos, dts) -> float:
    """Mean swept error area (scaled units) of Euler reproductions from each demonstration's start.

    All starts are integrated together, each with its own dt, for as many steps as its demonstration
    has samples: the protocol the benchmarks score, applied to the training demonstrations.
    (:meth:`PositionPrimitive.rollout` takes one dt for all starts, hence this loop.)
    """
    n_max = max(len(zd) for zd in z_demos)
    state = np.array([zd[0] for zd in z_demos])
    dts = np.asarray(dts)[:, None]
    path = np.empty((n_max, len(z_demos), state.shape[1]))
    path[0] = state
    for i in range(1, n_max):
        state = state + dts * field.velocity(state)
        if not np.all(np.isfinite(state)) or np.abs(state).max() > 1e6:
            return np.inf
        path[i] = state
    return float(np.mean([swept_error_area(zd, path[: len(zd), j]) for j, zd in enumerate(z_demos)]))


def _component_candidates(n_components) -> tuple[int | str, ...]:
    if isinstance(n_components, str):
        return (n_components,)
    if isinstance(n_components, (int, np.integer)):
        return (int(n_components),)
    values = tuple(n_components)
    if not values:
        raise ParameterError("n_components must not be an empty sequence")
    return values


def _single_threaded(function):
    """Run ``function`` with one BLAS thread.

    Every matrix in a fit is tiny: a multi-threaded BLAS only spins (EM measured 100x slower
    when the other core is busy).
    """

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1):
            return function(*args, **kwargs)

    return wrapper


@_single_threaded
def fit(
    demos: Sequence[Demonstration] | Demonstration,
    *,
    method: str = "cdsp",
    n_components: int | str | Sequence[int] = DEFAULT_COMPONENTS,
    gamma: float = DEFAULT_GAMMA,
    seed: int = 0,
    refine: bool = True,
    refine_samples: int = DEFAULT_REFINE_SAMPLES,
    refine_iterations: int = DEFAULT_REFINE_ITERATIONS,
    em_samples: int = DEFAULT_EM_SAMPLES,
    margin: float = DEFAULT_MARGIN,
    ridge: float = 1e-6,
    max_iter: int = 500,
    align_goals: bool = False,
    verbose: bool = False,
    region: Any = None,
    sd_options: Any = None,
) -> PositionPrimitive:
    """Learn a position primitive from demonstrations that share a goal.

    Every candidate solution (one per K in ``n_components``, plus the joint refinement of the
    best of them) passes the contraction check; among them the one whose Euler reproductions
    from the training demonstrations' starts sweep the least error area is returned.

    Args:
        demos: the demonstrations (same dimension, common goal).
        method: ``"cdsp"`` (learned constant metric M), ``"seds"`` (M = I), ``"gmr"``
            (unconstrained regression, no guarantee) or ``"cdsp-sd"`` (state-dependent
            metric M(x), certified on a region; see :mod:`cdsp.learn.state_dependent`).
        n_components: K, a sequence of candidate K, or ``"bic"`` to choose K by BIC among 3..10.
        gamma: contraction rate in time scaled by the demonstrations' mean duration T
            (the physical rate is gamma / T per second).
        seed: EM's random state; a fit is deterministic for a given seed.
        refine: run the joint problem (mixture parameters as decision variables too).
        refine_samples: samples the joint problem's objective is evaluated on.
        refine_iterations: IPOPT iteration cap of the joint problem.
        em_samples: samples EM runs on (an even subsample).
        margin: the LMIs are enforced as ``<= -margin I`` (scaled units).
        ridge: weight of a small penalty on |A_k|^2 (keeps unused components tame).
        max_iter: IPOPT iteration cap of the regression problem.
        align_goals: translate demonstrations onto their mean goal instead of refusing
            demonstrations that end at different goals.
        verbose: print progress to stderr.
        region: ``cdsp-sd`` only: the box the condition is enforced and verified on, as a
            :class:`~cdsp.region.Box` or a (d, 2) array of ``[low, high]`` rows [data units];
            None for the demonstrations' bounding box (goal included) enlarged by
            ``sd_options["region_margin"]`` (2, i.e. twice) of its size per side.
        sd_options: ``cdsp-sd`` only: a dict or
            :class:`~cdsp.learn.state_dependent.StateDependentOptions`.

    Returns:
        The learned :class:`~cdsp.ds.PositionPrimitive`; for ``cdsp``/``seds`` it has passed
        the numerical contraction check. For ``cdsp-sd`` a
        :class:`~cdsp.state_dependent_ds.StateDependentPrimitive` (same interface) that has
        passed the dense pointwise check on its region.

    Raises:
        DemonstrationError: unusable demonstrations.
        SolverError: IPOPT failed.
        CertificateError: the solution violates the contraction inequalities (for
            ``cdsp-sd``: no candidate passes the dense check on the region).
        ParameterError: bad hyper-parameters; for ``cdsp-sd`` an empty region box or one
            that does not contain the goal.
    """
    if method not in FIT_METHODS:
        raise ParameterError(f"method must be one of {FIT_METHODS}, got {method!r}")
    if method != "cdsp-sd" and (region is not None or sd_options is not None):
        raise ParameterError(f"region and sd_options apply to method 'cdsp-sd' only, not {method!r}")
    if not (np.isfinite(gamma) and gamma > 0):
        raise ParameterError(f"gamma must be a positive number, got {gamma!r}")
    k_candidates = _component_candidates(n_components)
    started = time.perf_counter()
    demos = _validated(demos, align_goals)
    goal = demos[0].goal
    x, xdot = _stack(demos)
    length = float(np.max(np.linalg.norm(x - goal, axis=1)))
    duration = float(np.mean([dm.duration for dm in demos]))
    z = (x - goal) / length
    v = xdot * (duration / length)
    d = z.shape[1]
    z_demos = [(dm.x - goal) / length for dm in demos]
    dts = [dm.mean_dt / duration for dm in demos]
    em_index = _even_subsample(len(z), em_samples)
    if method == "cdsp-sd":  # bad regions and options are refused before any solving
        sd = state_dependent.StateDependentOptions.from_value(sd_options).resolved(d)
        box = resolve_region(region, x, goal, sd.region_margin)
    info: dict[str, Any] = {
        "method": method, "gamma": gamma, "seed": seed,
        "n_demonstrations": len(demos), "n_samples": int(len(z)),
        "mean_dt": float(np.mean([dm.mean_dt for dm in demos])),
        "hyper_parameters": {
            "n_components": list(k_candidates), "gamma": gamma, "margin": margin, "ridge": ridge,
            "refine": refine, "refine_samples": refine_samples, "refine_iterations": refine_iterations,
            "em_samples": em_samples, "max_iter": max_iter,
        },
    }
    common = dict(goal=goal, length_scale=length, time_scale=duration)

    if method == "gmr":
        best = None
        for kc in k_candidates:
            joint = fit_joint_mixture(z[em_index], v[em_index], kc, seed=seed)
            mixture = joint.position_marginal()
            a_em, b_em = joint.regression()
            field = _scaled_field(mixture, a_em, b_em, method="gmr")
            sea = _reproduction_sea(field, z_demos, dts)
            if best is None or sea < best[0]:
                best = (sea, field)
        sea, field = best
        mixture, a_em, b_em = field.mixture, field.a, field.b
        info.update(solver_status="none (unconstrained GMR)", n_components=mixture.n_components,
                    fit_s=time.perf_counter() - started, reproduction_sea_scaled=sea,
                    velocity_mse_scaled=_velocity_mse(field, z, v))
        return PositionPrimitive(mixture=mixture, a=a_em, b=b_em, method="gmr", info=info, **common)

    learn_metric = method in ("cdsp", "cdsp-sd")
    scoring = (gamma, "cdsp" if method == "cdsp-sd" else method, z, v, z_demos, dts)
    candidates: list[_Candidate] = []
    stages: list[dict[str, Any]] = []
    solve_s = 0.0
    # --- steps 1-2: EM, then A_k and M with the mixture fixed, for each candidate K ----
    for kc in k_candidates:
        joint = fit_joint_mixture(z[em_index], v[em_index], kc, seed=seed)
        mixture = joint.position_marginal()
        a_em, _ = joint.regression()
        a0 = _feasible_start(a_em, gamma, margin)
        try:
            result, a, metric, _ = _solve_regression(mixture, a0, np.eye(d), z, v, learn_metric, gamma, margin, ridge, max_iter)
        except SolverError as exc:  # one K failing must not lose the others: recorded, skipped
            stages.append({"problem": "regression", "n_components": mixture.n_components, "status": exc.status,
                           "iterations": exc.iterations, "error": str(exc)})
            _log(verbose, f"K={mixture.n_components}: {exc}; candidate skipped")
            continue
        solve_s += result.seconds
        cand = _Candidate(f"regression K={mixture.n_components}", mixture, a, metric,
                          lmi_max_eigenvalue(a, metric, gamma), result.status, result.iterations)
        cand.score(*scoring)
        candidates.append(cand)
        stages.append({"problem": "regression", "n_components": mixture.n_components, "status": result.status,
                       "iterations": result.iterations, "seconds": result.seconds, "velocity_mse_scaled": cand.mse,
                       "lmi_max_eig": cand.worst, "reproduction_sea_scaled": cand.reproduction_sea})
        _log(verbose, f"K={mixture.n_components}: EM + regression problem {result.status} in {result.iterations} it "
             f"({result.seconds:.2f} s), lmi max eig {cand.worst:.2g}, reproduction SEA {cand.reproduction_sea:.4g}")
    if not candidates:
        failures = "; ".join(f"K={st['n_components']}: {st['status']}" for st in stages)
        raise SolverError(f"IPOPT solved the regression problem for no candidate K ({failures})",
                          status=str(stages[-1]["status"]), iterations=int(stages[-1]["iterations"]))
    feasible = [c for c in candidates if c.worst < 0]

    # --- step 3: everything free, warm-started from the best candidate -----------------
    if refine and feasible:
        base = min(feasible, key=lambda c: c.reproduction_sea)
        refined = _refine(base, z, v, learn_metric, gamma, margin, ridge, max_iter, refine_samples, refine_iterations)
        if refined is not None:
            cand, entry = refined
            solve_s += entry["seconds"]
            if cand is not None and cand.worst < 0:
                cand.score(*scoring)
                entry.update(velocity_mse_scaled=cand.mse, reproduction_sea_scaled=cand.reproduction_sea)
                candidates.append(cand)
                feasible.append(cand)
            stages.append(entry)
            _log(verbose, f"joint problem from {base.label}: {entry['status']} in {entry['iterations']} it "
                 f"({entry['seconds']:.2f} s), reproduction SEA {entry.get('reproduction_sea_scaled', float('nan')):.4g}")

    if method == "cdsp-sd":
        return _fit_state_dependent(feasible, candidates, stages, solve_s, info, common, z, v, z_demos, dts, box,
                                    gamma, ridge, sd, seed, started, verbose)  # fmt: skip

    # --- step 4: the guarantee is checked, not assumed -------------------------------
    # With no feasible candidate, the least violating one goes to the check, which refuses it.
    chosen = min(feasible, key=lambda c: c.reproduction_sea) if feasible else min(candidates, key=lambda c: c.worst)
    fit_s = time.perf_counter() - started
    info.update(n_components=chosen.mixture.n_components, selected=chosen.label, solver_status=chosen.status,
                iterations=sum(int(s.get("iterations", 0)) for s in stages), solve_s=solve_s, fit_s=fit_s,
                stages=stages, velocity_mse_scaled=chosen.mse, reproduction_sea_scaled=chosen.reproduction_sea,
                lmi_max_eig=chosen.worst)
    _log(verbose, f"selected {chosen.label}: lmi max eig {chosen.worst:.3g}, fit {fit_s:.2f} s")
    return certified_primitive(
        mixture=chosen.mixture, a=chosen.a, metric=chosen.metric, gamma=gamma, method=method, info=info, **common
    )


def _fit_state_dependent(feasible, candidates, stages, solve_s, info, common, z, v, z_demos, dts, box, gamma,
                         ridge, options, seed, started, verbose) -> StateDependentPrimitive:
    """Steps 5-6 of ``cdsp-sd``: the state-dependent stage from the constant-metric candidates, then the check.

    See :mod:`cdsp.learn.state_dependent`. Every candidate (each constant-metric one, and the
    state-dependent solution started from the best ``options.n_bases`` of them) is verified
    on the dense grid over ``box``; the passing one with the least reproduction error wins.
    """
    goal, length = common["goal"], common["length_scale"]
    scaled_box = box.scaled(goal, length)
    info["hyper_parameters"]["state_dependent"] = dataclasses.asdict(options)
    info["hyper_parameters"]["region"] = box.to_dict()
    if not feasible:  # not even a constant metric: nothing to start from
        chosen = min(candidates, key=lambda c: c.worst)
        raise CertificateError(
            f"the cdsp-sd fit found no constant-metric candidate to start from: largest LMI eigenvalue "
            f"{chosen.worst:.3g} (must be < 0); solver status {chosen.status}. The model is refused.",
            status=chosen.status, worst_eigenvalue=float(chosen.worst),
        )  # fmt: skip
    bases = sorted(feasible, key=lambda c: c.reproduction_sea)
    sd_candidates, sd_stages = state_dependent.state_dependent_candidates(
        bases, z, v, scaled_box, gamma, ridge, options, seed, log=lambda message: _log(verbose, message)
    )
    stages = stages + sd_stages
    solve_s += sum(s["seconds"] for s in sd_stages)
    by_label = {f"{c.label} (constant M)": c for c in bases}
    scores = {}
    for cand in sd_candidates:
        if cand.passed:
            base = by_label.get(cand.label)
            field = _scaled_field(cand.mixture, cand.a, method="gmr")  # the field only; certified separately
            scores[cand.label] = (base.reproduction_sea if base is not None else _reproduction_sea(field, z_demos, dts),
                                  _velocity_mse(field, z, v))  # fmt: skip
    passed = [c for c in sd_candidates if c.passed]
    if not passed:
        raise state_dependent.refuse(sd_candidates, str(stages[-1].get("status", "?")))
    chosen = min(passed, key=lambda c: scores[c.label][0])
    check = chosen.verification
    fit_s = time.perf_counter() - started
    region = CertifiedRegion(box=box, goal=goal, level=check["level"] * length**2, margin=check["margin"],
                             per_axis=check["per_axis"], lipschitz_margin=check["lipschitz_margin"])  # fmt: skip
    info.update(
        n_components=chosen.mixture.n_components, selected=chosen.label, solver_status=chosen.status,
        iterations=sum(int(s.get("iterations", 0)) for s in stages), solve_s=solve_s, fit_s=fit_s, stages=stages,
        velocity_mse_scaled=scores[chosen.label][1], reproduction_sea_scaled=scores[chosen.label][0],
        state_dependent=not chosen.label.endswith("(constant M)"), certified_margin=check["margin"],
        lipschitz_margin=check["lipschitz_margin"], certified_level=region.level, certified_box=box.to_dict(),
        n_checked=check["n_checked"], n_refused=sum(not c.passed for c in sd_candidates),
    )  # fmt: skip
    _log(verbose, f"selected {chosen.label}: certified margin {check['margin']:.3g} on {check['n_checked']} grid "
         f"states of {box}, level {region.level:.4g}, fit {fit_s:.2f} s")  # fmt: skip
    return StateDependentPrimitive(mixture=chosen.mixture, a=chosen.a, metric_mixture=chosen.metric_mixture,
                                   metrics=chosen.metrics, gamma=gamma, region=region, info=info, **common)  # fmt: skip


def _refine(base, z, v, learn_metric, gamma, margin, ridge, max_iter, refine_samples, refine_iterations):
    """The joint problem from ``base``, then the regression problem once more for its mixture.

    IPOPT stops at its iteration cap before the LMIs hold to full accuracy; re-solving the
    cheap, exact regression problem for the refined mixture restores them.

    Returns:
        (candidate or None, stage record).
    """
    k, d = base.mixture.n_components, z.shape[1]
    index = _even_subsample(len(z), refine_samples)
    built = problems.joint_problem(k, d, len(index), learn_metric)
    start = {
        "logits": np.log(base.mixture.priors + 1e-12),
        "means": base.mixture.means,
        "chol": problems.cholesky_entries(base.mixture.covariances),
        "a": base.a,
        "slack": problems.slack_from_lmis(base.a, base.metric, gamma, margin),
    }
    if learn_metric:
        start["metric_factor"] = problems.factor_from_metric(base.metric)
    x0 = built.variables.pack(start)
    lbx = np.full(built.variables.size, -np.inf)
    chol = built.variables.slices()["chol"]
    lbx[chol] = np.where(np.tile(problems.log_diagonal_mask(d), k), np.log(COVARIANCE_STD_FLOOR), -np.inf)
    x0[chol] = np.maximum(x0[chol], lbx[chol] + 1e-6)
    params = built.parameters.pack({"z": z[index].T, "v": v[index].T, "gamma": gamma, "margin": margin, "ridge": ridge})
    try:
        result = solve_problem(built, x0, params, lbx=lbx, max_iter=refine_iterations)
    except SolverError as exc:
        return None, {"problem": "joint", "status": exc.status, "iterations": exc.iterations, "seconds": 0.0}
    entry = {"problem": "joint", "n_components": k, "status": result.status, "iterations": result.iterations,
             "seconds": result.seconds, "n_samples": int(len(index))}
    values = built.variables.unpack(result.x)
    logits = values["logits"] - values["logits"].max()
    try:
        mixture = GaussianMixture(
            np.exp(logits) / np.exp(logits).sum(), values["means"], problems.covariances_from_entries(values["chol"], d)
        )
    except ParameterError:
        return None, entry
    metric0 = problems.metric_from_factor(values.get("metric_factor"), d)
    a0 = values["a"] if learn_metric else _feasible_start(values["a"], gamma, margin)
    try:
        polish, a, metric, _ = _solve_regression(mixture, a0, metric0, z, v, learn_metric, gamma, margin, ridge, max_iter)
    except SolverError:
        return None, entry
    entry["seconds"] += polish.seconds
    entry.update(polish_status=polish.status, polish_iterations=polish.iterations)
    cand = _Candidate(f"joint K={k}", mixture, a, metric, lmi_max_eigenvalue(a, metric, gamma),
                      polish.status, result.iterations + polish.iterations)
    entry["lmi_max_eig"] = cand.worst
    return cand, entry


def _solve_regression(mixture, a0, metric0, z, v, learn_metric, gamma, margin, ridge, max_iter):
    """Solve the regression problem (mixture fixed) from (a0, metric0); return (result, A, M, factor)."""
    k, d = mixture.n_components, z.shape[1]
    h = mixture.responsibilities(z)
    phi = (h[:, :, None] * z[:, None, :]).reshape(len(z), k * d)
    built = problems.regression_problem(k, d, learn_metric)
    start = {"a": a0, "slack": problems.slack_from_lmis(a0, metric0, gamma, margin)}
    if learn_metric:
        start["metric_factor"] = problems.factor_from_metric(metric0)
    params = built.parameters.pack(
        {"gram": phi.T @ phi / len(z), "cross": phi.T @ v / len(z), "gamma": gamma, "margin": margin, "ridge": ridge}
    )
    result = solve_problem(built, built.variables.pack(start), params, max_iter=max_iter)
    if not result.success:
        raise SolverError(
            f"IPOPT did not solve the {built.name} problem: {result.status} after {result.iterations} iterations",
            status=result.status,
            iterations=result.iterations,
        )
    values = built.variables.unpack(result.x)
    factor = values.get("metric_factor")
    return result, values["a"], problems.metric_from_factor(factor, d), factor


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
