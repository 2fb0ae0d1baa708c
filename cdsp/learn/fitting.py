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

A candidate competes only if its final solve converged (a K's regression problem, the joint
refinement's polish) and it fits the training velocities better than the linear field
``-c z`` (:func:`baseline_velocity_mse`); else it is skipped, and when none is left the fit
raises :class:`~cdsp.exceptions.SolverError` or :class:`~cdsp.exceptions.FitError`. Long
demonstrations are subsampled (:data:`MAX_FIT_SAMPLES`) and scored on at most
:data:`SCORING_POINTS` points; solves are limited by iterations, wall time is a safety stop
only (docs/fitting.md).

``gmr`` stops after step 1: plain Gaussian mixture regression, no guarantee (the baseline
that shows what the constraints cost and buy).

``cdsp-sd`` runs steps 1-3 as ``cdsp``, then the state-dependent stage of
:mod:`cdsp.learn.state_dependent` from the best constant-metric candidate(s); every
candidate is verified on a dense grid over the region box, and the passing one whose
reproductions sweep the least error area is returned as a
:class:`~cdsp.primitives.state_dependent.StateDependentPrimitive`.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from cdsp.certificates.contraction import is_positive_definite, lmi_max_eigenvalue
from cdsp.certificates.region import CertifiedRegion, resolve_region
from cdsp.data.demonstration import Demonstration, check_common_goal, goal_spread
from cdsp.data.gaussian_mixture import GaussianMixture, fit_joint_mixture
from cdsp.exceptions import CertificateError, FitError, ParameterError, SolverError
from cdsp.learn import problem as problems
from cdsp.learn import state_dependent
from cdsp.learn.solve import WALL_TIME_STATUS, solve_problem
from cdsp.metrics import swept_error_area
from cdsp.primitives.position import METHODS, PositionPrimitive
from cdsp.primitives.state_dependent import StateDependentPrimitive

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
#: Samples of one demonstration the fit's data terms (EM, the problems' velocity error, the
#: baseline) use at most: a longer demonstration is subsampled evenly, so a fit's cost does not
#: grow with the sample rate. LASA and the recorded tasks have 1000 per demonstration.
MAX_FIT_SAMPLES = 5000
#: Points of one demonstration the reproductions that score candidates are compared with (and
#: Euler steps they take) at most: a longer demonstration is resampled to this many points
#: evenly over its duration.
SCORING_POINTS = 1000


def _reporter(verbose: bool, progress: Callable[[str], None] | None) -> Callable[[str], None]:
    """Where the fit's progress lines go: ``progress`` if given, else stderr when ``verbose``, else nowhere."""

    def report(message: str) -> None:
        if progress is not None:
            progress(f"[cdsp.fit] {message}")
        elif verbose:
            print(f"[cdsp.fit] {message}", file=sys.stderr, flush=True)

    return report


def _even_subsample(n: int, m: int) -> np.ndarray:
    if n <= m:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, m).round().astype(int))


def _training_data(demos: Sequence[Demonstration], goal, length: float, duration: float):
    """Scaled positions and velocities, each demonstration evenly subsampled to :data:`MAX_FIT_SAMPLES`."""
    index = [_even_subsample(dm.n_samples, MAX_FIT_SAMPLES) for dm in demos]
    z = np.vstack([(dm.x[i] - goal) / length for dm, i in zip(demos, index)])
    v = np.vstack([dm.xdot[i] * (duration / length) for dm, i in zip(demos, index)])
    return z, v


def _scoring_paths(demos: Sequence[Demonstration], goal, length: float, duration: float):
    """The demonstrations as reproductions are scored against: at most :data:`SCORING_POINTS` each.

    A demonstration with more samples is resampled (linear interpolation) to that many points
    evenly over its duration, so scoring takes a fixed number of Euler steps at any sample rate.

    Returns:
        (scaled paths, Euler step of each in scaled time).
    """
    paths, dts = [], []
    for dm in demos:
        if dm.n_samples <= SCORING_POINTS:
            x, dt = dm.x, dm.mean_dt
        else:
            t = np.linspace(dm.t[0], dm.t[-1], SCORING_POINTS)
            x = np.column_stack([np.interp(t, dm.t, dm.x[:, i]) for i in range(dm.dim)])
            dt = dm.duration / (SCORING_POINTS - 1)
        paths.append((x - goal) / length)
        dts.append(dt / duration)
    return paths, dts


def baseline_velocity_mse(z: np.ndarray, v: np.ndarray) -> float:
    """Velocity error of the trivial field ``-c z`` (the best c >= 0 by least squares on the data).

    A learned field must reproduce the training velocities at least this well: a field that
    does worse (a runaway solve, a rate far too large for the data) is refused.
    """
    c = max(0.0, -float(np.sum(z * v)) / float(np.sum(z * z)))
    return float(np.mean(np.sum((v + c * z) ** 2, axis=1)))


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


def _validated(demos: Any, align_goals: bool, max_goal_spread: float | None) -> tuple[list[Demonstration], dict[str, Any]]:
    """The demonstrations (aligned on request) and, for the model's info, their goal spread before alignment."""
    # check_common_goal also refuses empty lists, non-Demonstrations and mixed dimensions.
    if max_goal_spread is not None and not align_goals:
        raise ParameterError("max_goal_spread applies with align_goals=True only")
    given = [demos] if isinstance(demos, Demonstration) else list(demos)
    checked = check_common_goal(given, align=align_goals, max_goal_spread=max_goal_spread)
    spread, scale, _ = goal_spread(given)
    return checked, {"aligned_goals": bool(align_goals), "goal_spread": spread, "goal_spread_relative": spread / scale}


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
    worse_than_baseline: bool = False
    refused_by_check: str | None = None

    @property
    def certifiable(self) -> bool:
        """Whether the candidate passes the whole certificate check (not only max eig < 0)."""
        return self.worst < 0 and self.refused_by_check is None

    def score(self, gamma: float, method: str, z, v, z_demos, dts) -> None:
        """Velocity error and reproduction error, only for candidates that pass the certificate check."""
        if self.worst < 0:
            try:
                field = _scaled_field(self.mixture, self.a, metric=self.metric, gamma=gamma, method=method)
            except CertificateError as exc:  # e.g. an LMI within rounding of 0, a nearly singular M
                self.refused_by_check = str(exc)
                return
            self.mse = _velocity_mse(field, z, v)
            self.reproduction_sea = _reproduction_sea(field, z_demos, dts)


def _reproduction_sea(field: PositionPrimitive, z_demos, dts) -> float:
    """Mean swept error area (scaled units) of Euler reproductions from each demonstration's start.

    All starts are integrated together, each with its own dt, for as many steps as its path
    has points: the protocol the benchmarks score, applied to the training demonstrations as
    :func:`_scoring_paths` gives them (at most :data:`SCORING_POINTS` steps, whatever the sample
    rate). (:meth:`PositionPrimitive.rollout` takes one dt for all starts, hence this loop.)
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


def _is_integer(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _component_candidates(n_components) -> tuple[int | str, ...]:
    accepted = "a positive integer K, a non-empty sequence of them, or 'bic'"
    if isinstance(n_components, str):
        if n_components != "bic":
            raise ParameterError(f"n_components must be {accepted}, got {n_components!r}")
        return (n_components,)
    if _is_integer(n_components):
        values = (n_components,)
    elif isinstance(n_components, Sequence) or isinstance(n_components, np.ndarray):
        values = tuple(n_components)
        if not values:
            raise ParameterError(f"n_components must be {accepted}, got an empty sequence")
    else:
        raise ParameterError(f"n_components must be {accepted}, got {n_components!r}")
    for value in values:
        if not (_is_integer(value) and value >= 1):
            raise ParameterError(f"n_components must be {accepted}, got {n_components!r}")
    return tuple(int(value) for value in values)


def _check_arguments(method, gamma, seed, refine, refine_samples, refine_iterations, em_samples, margin, ridge,
                     max_iter, align_goals, verbose, progress) -> None:
    """Every hyper-parameter of :func:`fit` checked up front: ParameterError naming it and what it accepts."""
    if not isinstance(method, str) or method not in FIT_METHODS:
        raise ParameterError(f"method must be one of {', '.join(FIT_METHODS)}, got {method!r}")
    numbers_ = {"gamma": (gamma, "a finite number > 0", lambda x: x > 0),
                "margin": (margin, "a finite number >= 0", lambda x: x >= 0),
                "ridge": (ridge, "a finite number >= 0", lambda x: x >= 0)}  # fmt: skip
    for name, (value, accepted, ok) in numbers_.items():
        real = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
        if not (real and np.isfinite(value) and ok(value)):
            raise ParameterError(f"{name} must be {accepted}, got {value!r}")
    integers = {"refine_samples": refine_samples, "refine_iterations": refine_iterations,
                "em_samples": em_samples, "max_iter": max_iter}  # fmt: skip
    for name, value in integers.items():
        if not (_is_integer(value) and value >= 1):
            raise ParameterError(f"{name} must be a positive integer, got {value!r}")
    if not (_is_integer(seed) and 0 <= seed < 2**32):
        raise ParameterError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    for name, value in {"refine": refine, "align_goals": align_goals, "verbose": verbose}.items():
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{name} must be True or False, got {value!r}")
    if progress is not None and not callable(progress):
        raise ParameterError(f"progress must be None or a function taking one str, got {progress!r}")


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
    max_goal_spread: float | None = None,
    verbose: bool = False,
    region: Any = None,
    sd_options: Any = None,
    progress: Callable[[str], None] | None = None,
) -> PositionPrimitive:
    """Learn a position primitive from demonstrations that share a goal.

    Every candidate solution (one per K in ``n_components``, plus the joint refinement of the
    best of them) whose final IPOPT solve converged, that passes the contraction check and
    that reproduces the training velocities better than the linear field ``-c (x - x*)``
    competes; among them the one whose Euler reproductions from the training demonstrations'
    starts sweep the least error area is returned. Demonstrations longer than
    :data:`MAX_FIT_SAMPLES` samples are subsampled evenly, and reproductions are scored on at
    most :data:`SCORING_POINTS` points per demonstration (docs/fitting.md).

    Args:
        demos: the demonstrations (same dimension, common goal).
        method: ``"cdsp"`` (learned constant metric M), ``"seds"`` (M = I), ``"gmr"``
            (unconstrained regression, no guarantee) or ``"cdsp-sd"`` (state-dependent
            metric M(x), certified on a region; see :mod:`cdsp.learn.state_dependent`).
        n_components: K, a sequence of candidate K, or ``"bic"`` to choose K by BIC among 3..10.
        gamma: contraction rate in time scaled by the demonstrations' mean duration T
            (the physical rate is gamma / T per second).
        seed: EM's random state; a fit is deterministic for a given seed (solves are limited
            by iterations, never by time, and run with one BLAS thread).
        refine: run the joint problem (mixture parameters as decision variables too).
        refine_samples: samples the joint problem's objective is evaluated on.
        refine_iterations: IPOPT iteration cap of the joint problem.
        em_samples: samples EM runs on (an even subsample).
        margin: the LMIs are enforced as ``<= -margin I`` (scaled units).
        ridge: weight of a small penalty on |A_k|^2 (keeps unused components tame).
        max_iter: IPOPT iteration cap of the regression problem; a candidate whose regression
            problem does not converge within it is skipped.
        align_goals: translate demonstrations onto their mean goal instead of refusing
            demonstrations that end at different goals, provided the goals spread by at most
            ``max_goal_spread`` (:func:`cdsp.data.demonstration.position_alignment_problem`, the
            rule ``cdsp fit --align-goals`` applies too). The spread before alignment is
            recorded in the model's info (``goal_spread``, ``goal_spread_relative``).
        max_goal_spread: largest goal spread ``align_goals`` accepts [data units]; default
            10 % of the motion's size (the largest distance of a sample from its goal);
            ``float("inf")`` for any.
        verbose: print progress to stderr.
        region: ``cdsp-sd`` only: the box the condition is enforced and verified on, as a
            :class:`~cdsp.certificates.region.Box` or a (d, 2) array of ``[low, high]`` rows [data units];
            None for the demonstrations' bounding box (goal included) enlarged by
            ``sd_options["region_margin"]`` (2, i.e. twice) of its size per side.
        sd_options: ``cdsp-sd`` only: a dict or
            :class:`~cdsp.learn.state_dependent.StateDependentOptions`.
        progress: called with one line per stage (the lines ``verbose`` prints), instead of
            printing them.

    Returns:
        The learned :class:`~cdsp.primitives.position.PositionPrimitive`; for ``cdsp``/``seds`` it has passed
        the numerical contraction check. For ``cdsp-sd`` a
        :class:`~cdsp.primitives.state_dependent.StateDependentPrimitive` (same interface) that has
        passed the dense pointwise check on its region.

    Raises:
        DemonstrationError: unusable demonstrations.
        SolverError: IPOPT converged for no candidate (the message names each candidate's
            status), or a solve hit its wall-clock safety stop.
        FitError: every candidate that passed its checks reproduces the training velocities
            worse than the linear field ``-c (x - x*)``.
        CertificateError: the solution violates the contraction inequalities (for
            ``cdsp-sd``: no candidate passes the dense check on the region).
        ParameterError: bad hyper-parameters (the message names the argument and what it
            accepts); for ``cdsp-sd`` an empty region box or one that does not contain the goal.
    """
    _check_arguments(method, gamma, seed, refine, refine_samples, refine_iterations, em_samples, margin, ridge,
                     max_iter, align_goals, verbose, progress)  # fmt: skip
    if method != "cdsp-sd" and (region is not None or sd_options is not None):
        raise ParameterError(f"region and sd_options apply to method 'cdsp-sd' only, not {method!r}")
    k_candidates = _component_candidates(n_components)
    gamma, margin, ridge = float(gamma), float(margin), float(ridge)
    log = _reporter(verbose, progress)
    started = time.perf_counter()
    demos, spread_info = _validated(demos, align_goals, max_goal_spread)
    goal = demos[0].goal
    length = max(float(np.max(np.linalg.norm(dm.x - goal, axis=1))) for dm in demos)
    duration = float(np.mean([dm.duration for dm in demos]))
    z, v = _training_data(demos, goal, length, duration)
    d = z.shape[1]
    z_demos, dts = _scoring_paths(demos, goal, length, duration)
    em_index = _even_subsample(len(z), em_samples)
    baseline = baseline_velocity_mse(z, v)
    if method == "cdsp-sd":  # bad regions and options are refused before any solving
        sd = state_dependent.StateDependentOptions.from_value(sd_options).resolved(d)
        box = resolve_region(region, np.vstack([dm.x for dm in demos]), goal, sd.region_margin)
    n_samples = sum(dm.n_samples for dm in demos)
    info: dict[str, Any] = {
        "method": method, "gamma": gamma, "seed": seed,
        "n_demonstrations": len(demos), "n_samples": int(n_samples), "n_fit_samples": int(len(z)),
        "mean_dt": float(np.mean([dm.mean_dt for dm in demos])),
        "baseline_velocity_mse_scaled": baseline, **spread_info,
        "hyper_parameters": {
            "n_components": list(k_candidates), "gamma": gamma, "margin": margin, "ridge": ridge,
            "refine": refine, "refine_samples": refine_samples, "refine_iterations": refine_iterations,
            "em_samples": em_samples, "max_iter": max_iter,
        },
    }
    common = dict(goal=goal, length_scale=length, time_scale=duration)
    log(f"{method} fit on {len(demos)} demonstrations, {n_samples} samples ({len(z)} used, at most "
        f"{MAX_FIT_SAMPLES} per demonstration), candidates K {', '.join(map(str, k_candidates))}")  # fmt: skip

    if method == "gmr":
        best, least_mse = None, np.inf
        for kc in k_candidates:
            joint = fit_joint_mixture(z[em_index], v[em_index], kc, seed=seed)
            mixture = joint.position_marginal()
            a_em, b_em = joint.regression()
            field = _scaled_field(mixture, a_em, b_em, method="gmr")
            sea, mse = _reproduction_sea(field, z_demos, dts), _velocity_mse(field, z, v)
            log(f"K={mixture.n_components}: GMR, velocity error {mse:.4g} (baseline {baseline:.4g}), "
                f"reproduction SEA {sea:.4g}")  # fmt: skip
            least_mse = min(least_mse, mse)
            if mse <= baseline and (best is None or sea < best[0]):
                best = (sea, mse, field)
        if best is None:
            raise _worse_than_baseline("gmr", least_mse, baseline)
        sea, mse, field = best
        mixture, a_em, b_em = field.mixture, field.a, field.b
        info.update(solver_status="none (unconstrained GMR)", n_components=mixture.n_components,
                    fit_s=time.perf_counter() - started, reproduction_sea_scaled=sea, velocity_mse_scaled=mse)
        return PositionPrimitive(mixture=mixture, a=a_em, b=b_em, method="gmr", info=info, **common)

    learn_metric = method in ("cdsp", "cdsp-sd")
    scoring = (gamma, "cdsp" if method == "cdsp-sd" else method, z, v, z_demos, dts)
    candidates: list[_Candidate] = []
    stages: list[dict[str, Any]] = []
    solve_s = 0.0
    # --- steps 1-2: EM, then A_k and M with the mixture fixed, for each candidate K ----
    for number, kc in enumerate(k_candidates, start=1):
        joint = fit_joint_mixture(z[em_index], v[em_index], kc, seed=seed)
        mixture = joint.position_marginal()
        a_em, _ = joint.regression()
        a0 = _feasible_start(a_em, gamma, margin)
        try:
            result, a, metric, _ = _solve_regression(mixture, a0, np.eye(d), z, v, learn_metric, gamma, margin, ridge, max_iter)
        except SolverError as exc:  # one K failing must not lose the others: recorded, skipped
            if exc.status == WALL_TIME_STATUS:  # a safety stop ends the fit: skipping would change the result
                raise
            stages.append({"problem": "regression", "n_components": mixture.n_components, "status": exc.status,
                           "iterations": exc.iterations, "error": str(exc)})
            log(f"K={mixture.n_components} ({number}/{len(k_candidates)}): {exc}; candidate skipped")
            continue
        solve_s += result.seconds
        cand = _Candidate(f"regression K={mixture.n_components}", mixture, a, metric,
                          lmi_max_eigenvalue(a, metric, gamma), result.status, result.iterations)
        cand.score(*scoring)
        candidates.append(cand)
        stages.append({"problem": "regression", "n_components": mixture.n_components, "status": result.status,
                       "iterations": result.iterations, "stalled": result.stalled, "seconds": result.seconds,
                       "velocity_mse_scaled": cand.mse,
                       "lmi_max_eig": cand.worst, "reproduction_sea_scaled": cand.reproduction_sea})
        _mark_worse_than_baseline(cand, stages[-1], baseline)
        log(f"K={mixture.n_components} ({number}/{len(k_candidates)}): EM + regression problem {result.status} in "
            f"{result.iterations} it ({result.seconds:.2f} s), lmi max eig {cand.worst:.2g}, reproduction SEA "
            f"{cand.reproduction_sea:.4g}" + ("; worse than the baseline, skipped" if cand.worse_than_baseline else ""))  # fmt: skip
    if not candidates:
        failures = "; ".join(f"K={st['n_components']}: {st['status']} after {st['iterations']} iterations"
                             for st in stages)  # fmt: skip
        raise SolverError(
            f"the {method} fit is refused: IPOPT did not converge on the regression problem for any candidate K "
            f"({failures}). A large contraction rate makes the problem hard to solve: try a smaller gamma "
            f"(gamma= in cdsp.fit, --gamma on the command line; now {gamma:g}, default {DEFAULT_GAMMA:g}) or a "
            f"larger max_iter= (now {max_iter})",
            status=str(stages[-1]["status"]), iterations=int(stages[-1]["iterations"]),
        )  # fmt: skip
    feasible = [c for c in candidates if c.certifiable and not c.worse_than_baseline]

    # --- step 3: everything free, warm-started from the best candidate -----------------
    if refine and feasible:
        base = min(feasible, key=lambda c: c.reproduction_sea)
        log(f"joint problem from {base.label} ...")
        cand, entry = _refine(base, z, v, learn_metric, gamma, margin, ridge, max_iter, refine_samples, refine_iterations)
        solve_s += entry["seconds"]
        if cand is not None and cand.worst < 0:
            cand.score(*scoring)
            entry.update(velocity_mse_scaled=cand.mse, reproduction_sea_scaled=cand.reproduction_sea)
            _mark_worse_than_baseline(cand, entry, baseline)
            candidates.append(cand)
            if cand.certifiable and not cand.worse_than_baseline:
                feasible.append(cand)
        stages.append(entry)
        log(f"joint problem from {base.label}: {entry['status']} in {entry['iterations']} it, polish "
            f"{entry.get('polish_status', '-')} ({entry['seconds']:.2f} s), reproduction SEA "
            f"{entry.get('reproduction_sea_scaled', float('nan')):.4g}" + (f"; skipped: {entry['error']}" if "error" in entry else ""))  # fmt: skip

    if not feasible and any(c.certifiable for c in candidates):  # certified, but all worse than the baseline
        best = min((c for c in candidates if c.certifiable), key=lambda c: c.mse)
        raise _worse_than_baseline(method, best.mse, baseline)
    if method == "cdsp-sd":
        return _fit_state_dependent(feasible, candidates, stages, solve_s, info, common, z, v, z_demos, dts, box,
                                    gamma, ridge, sd, seed, started, log, baseline)  # fmt: skip

    # --- step 4: the guarantee is checked, not assumed -------------------------------
    # With no feasible candidate, the least violating one goes to the check, which refuses it.
    chosen = min(feasible, key=lambda c: c.reproduction_sea) if feasible else min(candidates, key=lambda c: c.worst)
    fit_s = time.perf_counter() - started
    info.update(n_components=chosen.mixture.n_components, selected=chosen.label, solver_status=chosen.status,
                iterations=sum(int(s.get("iterations", 0)) for s in stages), solve_s=solve_s, fit_s=fit_s,
                stages=stages, velocity_mse_scaled=chosen.mse, reproduction_sea_scaled=chosen.reproduction_sea,
                lmi_max_eig=chosen.worst)
    log(f"selected {chosen.label}: lmi max eig {chosen.worst:.3g}, fit {fit_s:.2f} s")
    return certified_primitive(
        mixture=chosen.mixture, a=chosen.a, metric=chosen.metric, gamma=gamma, method=method, info=info, **common
    )


def _mark_worse_than_baseline(cand: _Candidate, entry: dict[str, Any], baseline: float) -> None:
    """Record (in the candidate and its stage entry) whether it fits the velocities worse than ``-c z``."""
    cand.worse_than_baseline = bool(cand.certifiable and not cand.mse <= baseline)
    if cand.refused_by_check is not None:
        entry["refused"] = f"certificate check: {cand.refused_by_check}"
    if cand.worse_than_baseline:
        entry["refused"] = f"velocity error {cand.mse:.4g} above the linear baseline's {baseline:.4g}"


def _worse_than_baseline(method: str, mse: float, baseline: float) -> FitError:
    return FitError(
        f"the {method} fit is refused: the learned field reproduces the training velocities worse (mean squared "
        f"error {mse:.4g}, scaled units) than the linear field -c (x - x*) fitted to the same data ({baseline:.4g}). "
        "A contraction rate far too large for the data does this: try a smaller gamma (gamma= in cdsp.fit, --gamma "
        f"on the command line; default {DEFAULT_GAMMA:g}), or check that the demonstrations move to their goal",
        velocity_error=float(mse), baseline_error=float(baseline),
    )  # fmt: skip


def _fit_state_dependent(feasible, candidates, stages, solve_s, info, common, z, v, z_demos, dts, box, gamma,
                         ridge, options, seed, started, log, baseline) -> StateDependentPrimitive:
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
        bases, z, v, scaled_box, gamma, ridge, options, seed, log=log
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
    if not any(scores[c.label][1] <= baseline for c in passed):
        raise _worse_than_baseline("cdsp-sd", min(scores[c.label][1] for c in passed), baseline)
    passed = [c for c in passed if scores[c.label][1] <= baseline]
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
    log(f"selected {chosen.label}: certified margin {check['margin']:.3g} on {check['n_checked']} grid "
         f"states of {box}, level {region.level:.4g}, fit {fit_s:.2f} s")  # fmt: skip
    return StateDependentPrimitive(mixture=chosen.mixture, a=chosen.a, metric_mixture=chosen.metric_mixture,
                                   metrics=chosen.metrics, gamma=gamma, region=region, info=info, **common)  # fmt: skip


def _refine(base, z, v, learn_metric, gamma, margin, ridge, max_iter, refine_samples, refine_iterations):
    """The joint problem from ``base``, then the regression problem once more for its mixture.

    IPOPT stops at its iteration cap before the LMIs hold to full accuracy (by design: its
    last iterate is only a warm start); re-solving the cheap, exact regression problem for the
    refined mixture restores them. That final solve must converge, else no candidate.

    Returns:
        (candidate or None, stage record; ``error`` in it says why there is no candidate).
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
        if exc.status == WALL_TIME_STATUS:
            raise
        return None, {"problem": "joint", "n_components": k, "status": exc.status, "iterations": exc.iterations,
                      "seconds": 0.0, "error": f"joint problem: {exc}"}  # fmt: skip
    if not result.success:
        return None, {"problem": "joint", "n_components": k, "status": result.status, "iterations": result.iterations,
                      "seconds": result.seconds, "error": f"joint problem ended with {result.status}"}  # fmt: skip
    entry = {"problem": "joint", "n_components": k, "status": result.status, "iterations": result.iterations,
             "seconds": result.seconds, "n_samples": int(len(index))}
    values = built.variables.unpack(result.x)
    logits = values["logits"] - values["logits"].max()
    try:
        mixture = GaussianMixture(
            np.exp(logits) / np.exp(logits).sum(), values["means"], problems.covariances_from_entries(values["chol"], d)
        )
    except ParameterError as exc:
        entry["error"] = f"joint problem gave an unusable mixture: {exc}"
        return None, entry
    metric0 = problems.metric_from_factor(values.get("metric_factor"), d)
    a0 = values["a"] if learn_metric else _feasible_start(values["a"], gamma, margin)
    try:
        polish, a, metric, _ = _solve_regression(mixture, a0, metric0, z, v, learn_metric, gamma, margin, ridge, max_iter)
    except SolverError as exc:
        if exc.status == WALL_TIME_STATUS:
            raise
        entry.update(polish_status=exc.status, polish_iterations=exc.iterations, error=f"polish: {exc}")
        return None, entry
    entry["seconds"] += polish.seconds
    entry.update(polish_status=polish.status, polish_iterations=polish.iterations)
    cand = _Candidate(f"joint K={k}", mixture, a, metric, lmi_max_eigenvalue(a, metric, gamma),
                      polish.status, result.iterations + polish.iterations)
    entry["lmi_max_eig"] = cand.worst
    return cand, entry


def _solve_regression(mixture, a0, metric0, z, v, learn_metric, gamma, margin, ridge, max_iter):
    """Solve the regression problem (mixture fixed) from (a0, metric0); return (result, A, M, factor).

    It is always a final solve (of a candidate, or the polish of the joint problem's), so it
    must converge: Maximum_Iterations_Exceeded and the like are a SolverError. A solve that
    reaches its iteration cap is restarted once from its last (A, M) with the slacks recomputed
    from the LMIs: where an LMI is active its slack factor is rank deficient and IPOPT can stall
    a little infeasible (3e-5) at a stationary point; the consistent restart then converges in
    a few iterations. The iterations of both solves are reported.
    """
    k, d = mixture.n_components, z.shape[1]
    h = mixture.responsibilities(z)
    phi = (h[:, :, None] * z[:, None, :]).reshape(len(z), k * d)
    built = problems.regression_problem(k, d, learn_metric)
    params = built.parameters.pack(
        {"gram": phi.T @ phi / len(z), "cross": phi.T @ v / len(z), "gamma": gamma, "margin": margin, "ridge": ridge}
    )
    iterations = 0
    for attempt in range(2):
        start = {"a": a0, "slack": problems.slack_from_lmis(a0, metric0, gamma, margin)}
        if learn_metric:
            start["metric_factor"] = problems.factor_from_metric(metric0)
        result = solve_problem(built, built.variables.pack(start), params, max_iter=max_iter)
        iterations += result.iterations
        if result.converged or result.status != "Maximum_Iterations_Exceeded":
            break
        values = built.variables.unpack(result.x)
        a0 = values["a"]
        if learn_metric:
            metric0 = problems.metric_from_factor(values["metric_factor"], d)
    result = dataclasses.replace(result, iterations=iterations)
    if not result.converged:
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
