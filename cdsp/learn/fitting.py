"""Fitting a position primitive: :func:`fit` checks its arguments and hands them to the method's fitter.

Every method starts the same way: the demonstrations (one goal, or aligned onto their mean
goal) become :class:`~cdsp.learn.training_data.TrainingData` in goal-centred coordinates
scaled by L = the largest distance of a sample to the goal and T = the mean duration, and EM
(:mod:`cdsp.learn.em`) fits a joint mixture on [z; zdot] per candidate K. Then, by method
(:data:`FITTERS`, one for every name of :mod:`cdsp.methods`):

- ``cdsp``/``seds``: IPOPT under the contraction LMIs in a learned metric M or M = I
  (:mod:`cdsp.learn.constant_metric`);
- ``cdsp-sd``: those candidates, then convex steps towards a state-dependent metric,
  every candidate verified on a dense grid of a region (:mod:`cdsp.learn.state_dependent`);
- ``cdsp-warp``: a ``cdsp`` field, a diffeomorphism matched to straighten its errors, and a
  ``cdsp`` field in those coordinates, certified everywhere (:mod:`cdsp.learn.warp`);
- ``gmr``: plain Gaussian mixture regression, no guarantee (:mod:`cdsp.learn.gmr`).

A candidate competes only if its final solve converged, it passes its certificate check and
it fits the training velocities better than the linear field ``-c z``
(:func:`~cdsp.learn.scoring.baseline_velocity_mse`); of those, the one whose Euler
reproductions from the training demonstrations' starts sweep the least error area is
returned. Solves are limited by iterations, wall time is a safety stop only (docs/fitting.md).
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from cdsp import methods
from cdsp.certificates.region import resolve_region
from cdsp.data.demonstration import Demonstration, check_common_goal, goal_spread
from cdsp.exceptions import ParameterError
from cdsp.learn.constant_metric.fit import fit_constant_metric
from cdsp.learn.gmr import fit_gmr
from cdsp.learn.options import (
    DEFAULT_COMPONENTS,
    DEFAULT_EM_SAMPLES,
    DEFAULT_GAMMA,
    DEFAULT_MARGIN,
    DEFAULT_REFINE_ITERATIONS,
    DEFAULT_REFINE_SAMPLES,
    TRAJECTORY_WEIGHT,
    ConstantMetricOptions,
    EmOptions,
    FitOptions,
    StateDependentOptions,
    WarpOptions,
)
from cdsp.learn.record import FitRecord, reporter
from cdsp.learn.state_dependent.fit import fit_state_dependent
from cdsp.learn.training_data import MAX_FIT_SAMPLES, TrainingData
from cdsp.learn.warp.fit import fit_warped
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.warped import WarpedPrimitive

#: The function that fits each method of :mod:`cdsp.methods`: ``fitter(data, options, record)``.
FITTERS: dict[str, Callable[[TrainingData, FitOptions, FitRecord], PositionPrimitive | WarpedPrimitive]] = {
    "cdsp": functools.partial(fit_constant_metric, learn_metric=True),
    "cdsp-traj": functools.partial(fit_constant_metric, learn_metric=True),
    "cdsp-sd": fit_state_dependent,
    "cdsp-warp": fit_warped,
    "seds": functools.partial(fit_constant_metric, learn_metric=False),
    "gmr": fit_gmr,
}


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
    warp_options: Any = None,
    progress: Callable[[str], None] | None = None,
) -> PositionPrimitive | WarpedPrimitive:
    """Learn a position primitive from demonstrations that share a goal.

    Of the candidates (one per K, plus the joint refinement of the best) that converged, pass
    their certificate check and fit the velocities better than the linear field ``-c (x - x*)``,
    the one whose reproductions sweep the least error area is returned (docs/fitting.md).

    Args:
        demos: the demonstrations (same dimension, common goal).
        method: a name of :mod:`cdsp.methods`: ``"cdsp"`` (learned constant metric M),
            ``"seds"`` (M = I), ``"gmr"`` (no guarantee) or ``"cdsp-sd"`` (state-dependent
            metric, certified on a region).
        n_components: K, a sequence of candidate K, or ``"bic"`` to choose K by BIC among 3..10.
        gamma: contraction rate in time scaled by the mean duration T (gamma / T per second).
        seed: EM's random state; a fit is deterministic for a seed (solves are limited by
            iterations, never by time, and run with one BLAS thread).
        refine, refine_samples, refine_iterations, em_samples, margin, ridge, max_iter: the
            EM and IPOPT hyper-parameters (:class:`~cdsp.learn.options.EmOptions`,
            :class:`~cdsp.learn.options.ConstantMetricOptions`).
        align_goals: translate demonstrations onto their mean goal when their goals spread by
            at most ``max_goal_spread`` [data units; default 10 % of the motion's size]
            (:func:`cdsp.data.demonstration.position_alignment_problem`); the spread is recorded
            in the info (``goal_spread``, ``goal_spread_relative``).
        verbose: print progress to stderr; ``progress``: a function that gets those lines instead.
        region: ``cdsp-sd`` only: the box (a :class:`~cdsp.certificates.region.Box` or (d, 2)
            ``[low, high]`` rows [data units]) the condition is certified on; None for the
            demonstrations' bounding box (goal included) enlarged by ``region_margin`` per side.
        sd_options: ``cdsp-sd`` only: a dict or :class:`~cdsp.learn.options.StateDependentOptions`.
        warp_options: ``cdsp-warp`` only: a dict or :class:`~cdsp.learn.options.WarpOptions`.

    Returns:
        A :class:`~cdsp.primitives.position.PositionPrimitive` that has passed its check, for
        ``cdsp-sd`` a :class:`~cdsp.primitives.state_dependent.StateDependentPrimitive`, for
        ``cdsp-warp`` a :class:`~cdsp.primitives.warped.WarpedPrimitive`.

    Raises:
        DemonstrationError: unusable demonstrations.
        SolverError: IPOPT converged for no candidate, or a solve hit its wall-clock safety stop.
        FitError: every checked candidate fits the velocities worse than ``-c (x - x*)``.
        CertificateError: no candidate passes its contraction check.
        ParameterError: a bad argument (the message names it and what it accepts).
    """
    _check_arguments(method, gamma, seed, refine, refine_samples, refine_iterations, em_samples, margin, ridge,
                     max_iter, align_goals, verbose, progress)  # fmt: skip
    if methods.method(method).metric != "state-dependent" and (region is not None or sd_options is not None):
        raise ParameterError(f"region and sd_options apply to method 'cdsp-sd' only, not {method!r}")
    if methods.method(method).metric != "warped" and warp_options is not None:
        raise ParameterError(f"warp_options apply to method 'cdsp-warp' only, not {method!r}")
    options = FitOptions(method, EmOptions(_component_candidates(n_components), seed, em_samples),
                         ConstantMetricOptions(float(gamma), float(margin), float(ridge), max_iter, refine,
                                               refine_samples, refine_iterations,
                                               trajectory_weight=TRAJECTORY_WEIGHT if method == "cdsp-traj" else 0.0))  # fmt: skip
    record = FitRecord({}, reporter(verbose, progress), time.perf_counter())
    demos, spread_info = _validated(demos, align_goals, max_goal_spread)
    data = TrainingData.from_demonstrations(demos)
    if methods.method(method).metric == "state-dependent":  # bad regions and options are refused before solving
        options = _with_region(options, sd_options, region, demos, data)
    if methods.method(method).metric == "warped":
        options = dataclasses.replace(options, warp=WarpOptions.from_value(warp_options))
    record.info.update(_info(demos, data, options, spread_info))
    record.log(f"{method} fit on {len(demos)} demonstrations, {record.info['n_samples']} samples ({len(data.z)} used, "
               f"at most {MAX_FIT_SAMPLES} per demonstration), candidates K "
               f"{', '.join(map(str, options.em.n_components))}")  # fmt: skip
    return FITTERS[method](data, options, record)


def _with_region(options: FitOptions, sd_options: Any, region: Any, demos, data: TrainingData) -> FitOptions:
    """``options`` with the state-dependent options (resolved for the dimension) and the region box, both checked."""
    sd = StateDependentOptions.from_value(sd_options).resolved(data.dim)
    box = resolve_region(region, np.vstack([dm.x for dm in demos]), data.goal, sd.region_margin)
    return FitOptions(options.method, options.em, options.solver, sd, box)


def _info(demos: list[Demonstration], data: TrainingData, options: FitOptions, spread_info: dict) -> dict[str, Any]:
    """The model's info before fitting: the method, the data, the hyper-parameters."""
    solver = options.solver
    return {
        "method": options.method, "gamma": solver.gamma, "seed": options.em.seed,
        "n_demonstrations": len(demos), "n_samples": int(sum(dm.n_samples for dm in demos)),
        "n_fit_samples": int(len(data.z)), "mean_dt": float(np.mean([dm.mean_dt for dm in demos])),
        "baseline_velocity_mse_scaled": data.baseline, **spread_info,
        "hyper_parameters": {
            "n_components": list(options.em.n_components), "gamma": solver.gamma, "margin": solver.margin,
            "ridge": solver.ridge, "refine": solver.refine, "refine_samples": solver.refine_samples,
            "refine_iterations": solver.refine_iterations, "em_samples": options.em.samples,
            "max_iter": solver.max_iter,
            **({"trajectory_weight": solver.trajectory_weight, "trajectory_nodes": solver.trajectory_nodes,
                "trajectory_substeps": solver.trajectory_substeps, "trajectory_iterations": solver.trajectory_iterations}
               if solver.trajectory_weight > 0 else {}),
        },
    }  # fmt: skip


def _validated(demos: Any, align_goals: bool, max_goal_spread: float | None) -> tuple[list[Demonstration], dict[str, Any]]:
    """The demonstrations (aligned on request) and, for the model's info, their goal spread before alignment."""
    # check_common_goal also refuses empty lists, non-Demonstrations and mixed dimensions.
    if max_goal_spread is not None and not align_goals:
        raise ParameterError("max_goal_spread applies with align_goals=True only")
    given = [demos] if isinstance(demos, Demonstration) else list(demos)
    checked = check_common_goal(given, align=align_goals, max_goal_spread=max_goal_spread)
    spread, scale, _ = goal_spread(given)
    return checked, {"aligned_goals": bool(align_goals), "goal_spread": spread, "goal_spread_relative": spread / scale}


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
    methods.method(method)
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
