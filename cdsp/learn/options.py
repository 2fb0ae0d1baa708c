"""The hyper-parameters of a fit, as frozen values: what :func:`cdsp.fit` hands to a fitting function.

:func:`cdsp.learn.fitting.fit` checks its keyword arguments and packs them here; each fitting
function reads only the groups it uses (``gmr`` the EM options, ``cdsp``/``seds`` the EM and
solver options, ``cdsp-sd`` all three and the region).
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp.certificates.region import DEFAULT_REGION_MARGIN, Box
from cdsp.exceptions import ParameterError
from cdsp.learn.constant_metric.ipopt import SAFETY_SECONDS

#: Defaults, chosen on the LASA benchmark (see benchmarks/README.md).
DEFAULT_COMPONENTS = (6, 8, 10)
DEFAULT_GAMMA = 1.0  # contraction rate in time scaled by the mean duration
DEFAULT_MARGIN = 1e-4  # LMIs are enforced as <= -margin I, so the check has slack to spare
DEFAULT_EM_SAMPLES = 1000
DEFAULT_REFINE_SAMPLES = 200
DEFAULT_REFINE_ITERATIONS = 25
#: Weight of the reproductions' distance in the trajectory problem of ``cdsp-traj`` and ``cdsp-warp``
#: (:mod:`cdsp.learn.constant_metric.shooting`); chosen by leave-one-demonstration-out
#: (``benchmarks/warp_selection.py``, docs/certified_accuracy.md).
TRAJECTORY_WEIGHT = 10.0
#: Shooting nodes per training path in that problem (50 chosen over 25 by the same cross-validation).
TRAJECTORY_NODES = 50


@dataclasses.dataclass(frozen=True)
class EmOptions:
    """The mixtures EM fits: one per candidate number of components.

    Attributes:
        n_components: the candidate K, in order (an int each, or ``"bic"``).
        seed: EM's random state.
        samples: samples EM runs on (an even subsample of the fit's data).
    """

    n_components: tuple[int | str, ...]
    seed: int
    samples: int


@dataclasses.dataclass(frozen=True)
class ConstantMetricOptions:
    """The IPOPT problems of the constant-metric methods (see :mod:`cdsp.learn.constant_metric`).

    Attributes:
        gamma: contraction rate in scaled time.
        margin: the LMIs are enforced as ``<= -margin I``.
        ridge: weight of the penalty on |A_k|^2.
        max_iter: iteration cap of the regression problem.
        refine: run the joint problem from the best candidate.
        refine_samples: samples the joint problem's objective is evaluated on.
        refine_iterations: iteration cap of the joint problem.
        trajectory_weight: weight of the reproductions' distance to the demonstrations in the
            trajectory problem (:mod:`cdsp.learn.constant_metric.shooting`); 0: no trajectory problem.
        trajectory_nodes: shooting nodes per training path.
        trajectory_substeps: Euler steps per shooting interval.
        trajectory_iterations: iteration cap of the trajectory problem (its last iterate is a
            candidate like any other: checked, then compared by its reproductions).
    """

    gamma: float
    margin: float
    ridge: float
    max_iter: int
    refine: bool
    refine_samples: int
    refine_iterations: int
    trajectory_weight: float = 0.0
    trajectory_nodes: int = TRAJECTORY_NODES
    trajectory_substeps: int = 4
    trajectory_iterations: int = 30


@dataclasses.dataclass(frozen=True)
class StateDependentOptions:
    """Hyper-parameters of the ``cdsp-sd`` stage (sizes per problem; scaled units).

    Attributes:
        demo_points: training states taken evenly from the demonstrations.
        region_points: training states from a Sobol sample of the box (None: 96 in 2-D,
            192 in 3-D).
        spare_points: pool states that violate a full convex step join the sample (at most
            this many per step; at least one).
        pool_points: Sobol states (another scramble) the exact condition is evaluated on after
            each convex step.
        check_per_axis: the verification grid has ``check_per_axis``^d cell centres (None:
            160 in 2-D, 36 in 3-D).
        margin: a convex step is accepted when the exact condition is ``<= -margin / 2`` on
            the sample and the pool.
        region_margin: the default region is the demonstrations' bounding box (goal
            included) enlarged by this fraction of its size per side.
        tight_region_margin: when no convex step on the region beats the constant-metric
            candidates with every demonstration start in its certified region, the convex
            scheme runs once more, with half of ``max_solves``, on the demonstrations' bounding
            box enlarged by this fraction (if that box lies inside the region; 0: never). 0.5
            was chosen over 0 and 1 by leave-one-out on LASA's holdout training demonstrations
            (``benchmarks/warp_selection.py``, benchmarks/results/sd_selection).
        metric_bandwidth: s of the metric mixture (covariances Sigma_j + s^2 I), scaled units.
        correction_gain: the reproduction-aware part of the objective (see
            :func:`cdsp.learn.state_dependent.training.corrective_samples`): gain kappa of the
            corrective velocities, scaled units.
        correction_spread: standard deviation of the perturbations of the demonstration
            states, scaled units (0: no corrective samples, plain velocity error).
        correction_copies: perturbed copies of every demonstration sample.
        convex_steps: accepted convex steps from the best constant-metric candidate (0: none,
            only the constant-metric candidates compete).
        field_margin: the linearised condition is enforced as ``<= -field_margin I`` in a
            convex step (a cushion so that it holds between the sample states too).
        convex_seconds: wall-clock safety stop of the convex scheme per fit [s]: reaching it is
            an error (SolverError); the scheme's budget is ``max_solves``.
        max_solves: convex solves per fit (~0.1-0.2 s each, 1.4-3 s with their checks on
            LASA): the budget, so the result does not depend on the machine.
        background_prior: the convex scheme adds one broad mixture component (this prior, the
            others scaled by 1 - it) centred at the goal, with a contracting A to start
            (certified by any constant metric): far from the demonstrations it, not the
            widest demonstration component, dominates h, so the demonstration components
            are free to change where they act (0: no background component).
        background_scale: its standard deviation, as a fraction of the box's largest side.
        background_rate: its starting matrix is ``-background_rate gamma I`` (> 1/2: contracting
            at rate gamma in any metric; 1 left far starts of the box more than 0.1 mm from the
            goal after 5 durations).
        step_weight: initial weight of the step penalty (raised x4 when a step fails the
            exact condition, lowered /2 when it passes).
        min_metric_eigenvalue: lower bound on every M_j in a convex step (the mean M_j has trace d).
        field_ridge: ridge of a convex step's field, towards the current A_k.
    """

    demo_points: int = 100
    region_points: int | None = None
    spare_points: int = 48
    pool_points: int = 16384
    check_per_axis: int | None = None
    margin: float = 1e-3
    region_margin: float = DEFAULT_REGION_MARGIN
    tight_region_margin: float = 0.5
    metric_bandwidth: float = 0.25
    correction_gain: float = 10.0
    correction_spread: float = 0.03
    correction_copies: int = 1
    convex_steps: int = 30
    field_margin: float = 0.01
    convex_seconds: float = SAFETY_SECONDS
    max_solves: int = 10
    background_prior: float = 1e-2
    background_scale: float = 0.5
    background_rate: float = 1.5
    step_weight: float = 1e-2
    min_metric_eigenvalue: float = 1e-2
    field_ridge: float = 1e-4

    @classmethod
    def from_value(cls, value: Any) -> StateDependentOptions:
        """The options from None (the defaults), a dict of some of them, or the options themselves.

        Raises:
            ParameterError: an unknown option name, or another type.
        """
        return _options_from(cls, value, "state-dependent", {})

    def resolved(self, dim: int) -> StateDependentOptions:
        """Defaults that depend on the dimension filled in, and every value checked.

        Raises:
            ParameterError: naming the option and the values it accepts.
        """
        out = dataclasses.replace(
            self,
            region_points=self.region_points if self.region_points is not None else (96 if dim == 2 else 192),
            check_per_axis=self.check_per_axis if self.check_per_axis is not None else (160 if dim == 2 else 36),
        )
        for name in ("demo_points", "region_points", "pool_points", "check_per_axis", "max_solves"):
            _check_option(name, getattr(out, name), "a positive integer", integer=True, ok=lambda x: x >= 1)
        for name in ("spare_points", "correction_copies", "convex_steps"):
            _check_option(name, getattr(out, name), "an integer >= 0", integer=True, ok=lambda x: x >= 0)
        for name in ("metric_bandwidth", "convex_seconds"):
            _check_option(name, getattr(out, name), "a finite number > 0", ok=lambda x: x > 0)
        _check_option("background_rate", out.background_rate, "a finite number > 0.5", ok=lambda x: x > 0.5)
        for name in ("margin", "region_margin", "tight_region_margin", "correction_gain", "correction_spread", "min_metric_eigenvalue",
                     "field_ridge", "field_margin", "step_weight", "background_prior", "background_scale"):  # fmt: skip
            _check_option(name, getattr(out, name), "a finite number >= 0", ok=lambda x: x >= 0)
        return out


def _options_from(cls: type, value: Any, group: str, converters: Mapping[str, Any]) -> Any:
    """Options of type ``cls`` from None (the defaults), a dict of some of them (each value passed
    through ``converters[name]`` if there is one), or the options themselves.

    Raises:
        ParameterError: an unknown option name, or another type (naming the ``group``).
    """
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ParameterError(f"unknown {group} option(s) {unknown}; expected some of {sorted(names)}")
        return cls(**{name: converters[name](v) if name in converters else v for name, v in value.items()})
    raise ParameterError(f"expected {group} options as a dict or {cls.__name__}, got {value!r}")


def _betas(value: Any) -> tuple:
    """The warp option betas as a tuple (a list from JSON, say)."""
    try:
        return tuple(value)
    except TypeError:
        raise ParameterError(f"warp option betas must be a sequence of numbers in (0, 1], got {value!r}") from None


def _check_option(name: str, value: Any, accepted: str, *, integer: bool = False, ok=lambda x: True,
                  group: str = "state-dependent") -> None:  # fmt: skip
    """ParameterError naming the option (of ``group``) unless ``value`` is a real (or integer) number passing ``ok``."""
    kind = (int, np.integer) if integer else numbers.Real
    valid = isinstance(value, kind) and not isinstance(value, (bool, np.bool_)) and bool(np.isfinite(value))
    if not (valid and ok(value)):
        raise ParameterError(f"{group} option {name} must be {accepted}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class WarpOptions:
    """Hyper-parameters of the ``cdsp-warp`` stage (scaled units: the motion's size is 1).

    The warp ``phi`` is built by greedy matching (:mod:`cdsp.learn.warp.matching`) of the
    demonstrations' points onto targets; the latent ``cdsp`` field is then fitted in its coordinates.

    Attributes:
        target: what the demonstrations are matched onto: ``"reproduction"`` (the plain ``cdsp``
            field's reproductions from the same starts: the latent field, fitted anew, then
            retraces the demonstrations) or ``"lines"`` (straight lines to the goal at the same
            fraction of arc length).
        steps: at most this many warp steps (the matching stops earlier when no step helps); 100 was
            chosen over 25, 50 and 200 by leave-one-demonstration-out on the LASA holdout protocol's
            training demonstrations (``benchmarks/warp_selection.py``, docs/certified_accuracy.md).
        top: the worst-matched points tried as a step's centre.
        betas: fractions of a point's residual tried as a step's translation.
        radii: radii tried per candidate (geometric: from the invertibility bound, worst-points
            search, or ``pursuit_min_radius``, pursuit, to ``max_radius``).
        max_radius: the largest radius tried.
        margin: every step's invertibility margin is at least this (in (0, 1)). 0.05 (longer steps)
            lost the twenty-first round of leave-one-demonstration-out (``benchmarks/warp_selection.py``:
            mean SEA 160.8 against 144.8).
        min_singular_value: the warp's Jacobian at every matched point keeps a smallest singular
            value of at least this (a lower bound of it, :func:`cdsp.learn.warp.matching.match`):
            the x field ``J^-1 f`` is then at most this many times faster than the latent field
            there (0: no bound).
        sample_every: every this many-th point of each demonstration is matched (with the goal). 5 and 20
            lost to 10 in the twelfth and twentieth rounds of leave-one-demonstration-out (157.7 against
            150.6 with 30 trajectory iterations; 151.0 against 144.8).
        search: how matching steps are proposed (:mod:`cdsp.learn.warp.matching`): ``"pursuit"``
            (anywhere, with the least-squares translation), ``"worst-points"`` (centred on a
            worst-matched point, Perrin and Schlehuber-Caissier's) or ``"both"`` (each step the
            better). ``"pursuit"`` from radius 0.05 on 256 centres x 16 radii was chosen by the
            fifth round of leave-one-demonstration-out (``benchmarks/warp_selection.py``): mean
            SEA 150.7 against 191.2 for worst-points and 162.1 on 128 centres x 8 radii (the
            default while the pursuit step was too slow for 256 x 16 within the 5 s fit goal);
            "both" left a fold unconverged.
        pursuit_min_radius: the smallest radius the pursuit search tries.
        pursuit_centres: the pursuit search tries at most this many centres (every k-th matched
            point): its cost per step is centres x radii x matched points.
        pursuit_tries: the pursuit search checks the conditioning of at most this many of its
            best candidates per step (each also with its translation halved ``pursuit_halvings``
            times) before the matching stops.
        pursuit_halvings: how many times a candidate's translation is halved when it fails the
            conditioning check (2: half and a quarter).
        refit_rate: when the selected model does not reach the goal from the probe starts in time
            (:func:`cdsp.learn.warp.fit.probe_distance`: starts all around the goal at half the
            farthest demonstration start's distance, given half the time; the outcome is in
            ``info["probe"]`` either way), the fit is repeated with the contraction rate gamma
            times this, and the refit is kept if it reaches the goal (or ends nearer); 1: never.
        select_by_probe: a candidate must also pass the probe to be selected (the next by training
            SEA is tried; if none passes, the least-SEA one that reaches the goal from the training
            starts, which ``refit_rate`` then refits); False: the probe judges the selected model only.
            Both are on (2 and True) because they make far starts converge where the demonstrations
            do not show the way (LASA holdout: Multi_Models_1 and _2), and leave-one-demonstration-out
            does not object (``benchmarks/warp_selection.py``, eleventh round: mean SEA 150.6, against
            150.8 with neither and 154.7 with the refit alone).
        refit_passed_over: the refit at ``refit_rate`` times gamma runs also when the returned model
            passes the probe but a candidate with less training error was passed over for failing it;
            the refit is kept if it passes the probe with less training error. On by default: the
            eighteenth round of leave-one-demonstration-out (``benchmarks/warp_selection.py``) gave
            144.8 against 145.4, changing 6 of 30 motions (5 for the better).
        keep_plain: the plain ``cdsp`` field (no warp) competes too: the one whose reproductions of the
            training demonstrations sweep the least error area is returned.
        trajectory_weight: weight of the reproductions' distance to the demonstrations in the
            trajectory problem (:mod:`cdsp.learn.constant_metric.shooting`) that refits the plain
            field and every latent field; 0: none (the velocity-error fits alone, as before).
        trajectory_nodes: shooting nodes per training path of that problem.
        trajectory_substeps: Euler steps per shooting interval.
        trajectory_iterations: iteration cap of that problem: 50, chosen over 30 by the twelfth round
            of leave-one-demonstration-out (``benchmarks/warp_selection.py``: mean SEA 145.4 against
            150.6, no fold unconverged; the thirteenth's 80 gave 144.8, too little for the longer
            fits); ``cdsp-traj``'s own cap stays 30.
        threads: 2 (or more): the two base fields' warps and latent fits (the plain field's, and its
            trajectory refit's) run at once, in two threads; 1: one after the other. The model is the
            same either way (``cdsp.learn.warp.fit.side_by_side``); 1 suits fits already run in
            parallel, one per core.
    """

    target: str = "reproduction"
    steps: int = 100
    top: int = 5
    betas: tuple[float, ...] = (0.1, 0.25, 0.5, 0.8, 1.0)
    radii: int = 16
    max_radius: float = 2.0
    margin: float = 0.1
    min_singular_value: float = 0.1
    sample_every: int = 10
    search: str = "pursuit"
    pursuit_min_radius: float = 0.05
    pursuit_centres: int = 256
    pursuit_tries: int = 20
    pursuit_halvings: int = 2
    refit_rate: float = 2.0
    select_by_probe: bool = True
    keep_plain: bool = True
    trajectory_weight: float = TRAJECTORY_WEIGHT
    trajectory_nodes: int = TRAJECTORY_NODES
    trajectory_substeps: int = 4
    trajectory_iterations: int = 50
    refit_passed_over: bool = True
    threads: int = 2

    TARGETS = ("reproduction", "lines")
    SEARCHES = ("worst-points", "pursuit", "both")

    @classmethod
    def from_value(cls, value: Any) -> WarpOptions:
        """The options from None (the defaults), a dict of some of them, or the options themselves, checked.

        Raises:
            ParameterError: an unknown option name, another type, or a value out of range (naming it).
        """
        out = _options_from(cls, value, "warp", {"betas": _betas})
        out._check()
        return out

    def _check(self) -> None:
        if self.target not in self.TARGETS:
            raise ParameterError(f"warp option target must be one of {', '.join(self.TARGETS)}, got {self.target!r}")
        if self.search not in self.SEARCHES:
            raise ParameterError(f"warp option search must be one of {', '.join(self.SEARCHES)}, got {self.search!r}")
        for name in ("steps", "sample_every", "pursuit_halvings"):
            at_least = 1 if name == "sample_every" else 0
            _check_option(name, getattr(self, name), "a positive integer" if at_least else "an integer >= 0",
                          integer=True, ok=lambda x, low=at_least: x >= low, group="warp")  # fmt: skip
        for name in ("top", "radii", "pursuit_centres", "pursuit_tries", "trajectory_nodes", "trajectory_substeps", "trajectory_iterations",
                     "threads"):
            _check_option(name, getattr(self, name), "a positive integer", integer=True, ok=lambda x: x >= 1, group="warp")
        _check_option("trajectory_weight", self.trajectory_weight, "a finite number >= 0", ok=lambda x: x >= 0,
                      group="warp")  # fmt: skip
        _check_option("refit_rate", self.refit_rate, "a finite number >= 1", ok=lambda x: x >= 1, group="warp")
        _check_option("max_radius", self.max_radius, "a finite number > 0", ok=lambda x: x > 0, group="warp")
        _check_option("margin", self.margin, "a number in (0, 1)", ok=lambda x: 0 < x < 1, group="warp")
        _check_option("pursuit_min_radius", self.pursuit_min_radius, f"a number in (0, max_radius = {self.max_radius:g})",
                      ok=lambda x: 0 < x < self.max_radius, group="warp")  # fmt: skip
        _check_option("min_singular_value", self.min_singular_value, "a number in [0, 1)", ok=lambda x: 0 <= x < 1,
                      group="warp")  # fmt: skip
        if not self.betas:
            raise ParameterError("warp option betas must be a non-empty sequence of numbers in (0, 1]")
        for beta in self.betas:
            _check_option("betas", beta, "a sequence of numbers in (0, 1]", ok=lambda x: 0 < x <= 1, group="warp")
        for name in ("keep_plain", "select_by_probe", "refit_passed_over"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(f"warp option {name} must be True or False, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        """The options as JSON-able values (the model's ``info["hyper_parameters"]["warp"]``).

        ``threads`` is left out: it says how the fit runs, not what it fits (the model is the same with
        any), so two fits that differ only in it write the same model file, timings aside.
        """
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in dataclasses.fields(self)
                if f.name != "threads"}


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Everything a fitting function is told about how to fit.

    Attributes:
        method: the registered method's name (:mod:`cdsp.methods`).
        em: the EM options (every method).
        solver: the constant-metric problems' options (every method but ``gmr``, which
            records them only).
        state_dependent: ``cdsp-sd`` only, resolved for the dimension.
        region: ``cdsp-sd`` only: the box the condition is enforced and verified on [data units].
        warp: ``cdsp-warp`` only, checked.
    """

    method: str
    em: EmOptions
    solver: ConstantMetricOptions
    state_dependent: StateDependentOptions | None = None
    region: Box | None = None
    warp: WarpOptions | None = None
