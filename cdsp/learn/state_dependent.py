"""The ``cdsp-sd`` stage of :func:`cdsp.fit`: a state-dependent contraction metric.

The constant-metric fit (``cdsp``) gives candidates (mixture, A_k, M), each certified
globally by K LMIs. This stage keeps a candidate's mixture, frees A_k and the matrices M_j
of ``M(z) = sum_j w_j(z) M_j`` and enforces the condition of DESIGN.md section 2,
``J^T M + M J + Mdot + gamma M <= -margin I``, at training states: an even subsample of the
demonstrations, a Sobol sample of the region box, and states exchanged in from a pool.

Default path (:func:`sequential_candidates`): convex steps. The
condition is bilinear in (A_k, M_j): linear in the M_j for a fixed field and affine in the
A_k for fixed M_j (:mod:`cdsp.learn.metric_sdp`). Each step minimises the reproduction-aware
least-squares objective (:func:`corrective_samples`) subject to the condition linearised at
the current pair (a QP with small LMIs, Clarabel, ~0.1 s on LASA), then checks the exact
condition on the sample and a 16384-state Sobol pool with a backtracking line search, and
the dense grid (:func:`certificate`); a refused step shrinks the trust region. The start is
the best constant-metric candidate plus one broad *background* component at the goal
(:func:`with_background`, certified by the same constant metric): without it the widest
demonstration components dominate h far from the demonstrations, their A_k must then be
contracting on their own there, and on Sharpc even 5 % of the step towards the
least-squares field violated the condition on 92 % of the box (3 % with the background,
all within ~0.1 of the demonstrations). Measured on LASA (``cdsp bench lasa --methods
cdsp,cdsp-sd,seds``, benchmarks/results/lasa_all_sd): mean SEA 211.4 against cdsp's 219.1, a
state-dependent model selected on 12 of 30 motions (Sharpc 225 -> 158, JShape_2 451 -> 385,
PShape 360 -> 311), never worse than cdsp (the selection keeps the constant-metric
candidates), 6000 of 6000 region starts converged, median fit 3.5 s. What did not work, and
was removed: the homotopy ``(1 - lambda) A_base + lambda A_ls`` with a metric SDP per lambda
(the base's LMIs are active, so the SDP's best slack fell like -3 lambda: no lambda > 0 was
certified on Sharpc), and alternating metric SDP / constrained field (it stalls at the first
field step, whose constraints the re-centred metric cannot relax).

The earlier IPOPT path (``n_bases`` >= 1, :func:`solve_candidate`,
:func:`cdsp.learn.problem.state_dependent_problem`) is kept, off by default:

Design choices, and why:

- The weights w_j are the responsibilities of a *metric mixture*: the field's priors and
  means with covariances ``Sigma_j + s^2 I`` (``metric_bandwidth`` s). The field's own
  responsibilities switch sharply between narrow components, and Mdot grows with the
  weights' gradients; with the field's h_k as weights the solutions violated the condition by
  orders of magnitude between the sample points.
- The training constraint is the sufficient per-component form: Mdot is linear in
  ``f = sum_k h_k A_k z``, so the condition is exactly ``sum_k h_k(z) P_k(z) <= 0`` with
  ``P_k = A_k^T M + M A_k + Mdot_k + gamma M``, ``Mdot_k = sum_j (grad w_j . A_k z) M_j``.
  ``P_k <= -margin I`` for every k depends on z only through the smooth weights, so a finite
  sample generalises to the whole box far better (it reduces to the cdsp LMIs when all M_j
  are equal).
- The per-state principal-minor constraints are aggregated per group of states by a
  Kreisselmeier-Steinhauser bound (conservative), because IPOPT's sparse KKT solves cost
  ~0.3 ms per constraint row on this problem of ~100 variables.
- A constant metric (every M_j equal to the candidate's M) satisfies the condition
  everywhere, so the warm start is certified; the constant-metric candidates stay in the
  competition (each verified like any other), so a state-dependent solution is returned only
  when it passes the check *and* reproduces the demonstrations better.

A finite sample certifies only approximately, hence three steps after each fit:

1. cutting planes: after each solve the condition is evaluated on a pool of further Sobol
   states; the worst of them replace the spare slots and the problem is solved again
   (``rounds`` times at most);
2. verification of the exact condition on a regular grid of cell centres over the box
   (``check_per_axis``^d states), which the solver never saw: a candidate whose largest
   eigenvalue there is not negative is refused;
3. the certified region: ``{x in box : V(x) <= level}`` with level the minimum of
   ``V(z) = z^T M(z) z`` over a dense sample of the box's faces, shrunk by
   :data:`LEVEL_SAFETY` (DESIGN.md section 2: that sublevel set is forward invariant).

What is guaranteed: the condition holds at every check point with the reported margin, and
(by the sublevel argument) trajectories that start in the certified region stay in it and
converge, *if* the condition holds between check points too. That last step is not proved:
``lipschitz_margin`` estimates the worst value between grid points (margin + the largest
finite-difference slope x half a cell per axis); it is reported, not enforced, and is often
positive.

The certified level uses a boundary argument: ``{x in box : V <= c}`` is forward invariant
if V falls inside the box and the field enters the box wherever the sublevel meets a face,
so c is the least V over the sampled face points where the field does not point strictly
inwards (:func:`cdsp.certificates.contraction.face_exit_points`). The default box is the demonstrations'
bounding box enlarged by twice its size per side (``region_margin`` 2): with the 25 % of the
first version the goal sat close to a face and the sublevel held 23 of the 210 LASA
demonstration starts; with the larger box the constant-metric certificates (which hold
everywhere) reach the starts. The price: the state-dependent candidates must satisfy the
condition on a larger box.

What changed the objective: ``corrective_samples`` (perturbed demonstration states whose
target velocity pulls back onto the demonstration) make the regression reproduction-aware,
and ``active_threshold`` constrains each P_k only where its component acts. On LASA the
unconstrained least-squares field with corrective samples reproduces far better than
cdsp (Sharpc / Snake swept error area about 110-130 against 225 / 254), but the solutions
IPOPT reaches within the time budget violated the dense check, so they were refused and the
constant-metric candidate was returned (29 of 30 LASA motions); hence the convex path above.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cdsp.certificates.contraction import (
    pointwise_max_eigenvalues,
    responsibilities_and_gradients,
    verify_pointwise_condition,
)
from cdsp.certificates.region import DEFAULT_REGION_MARGIN, Box
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import CertificateError, ParameterError, SolverError
from cdsp.learn import problem as problems
from cdsp.learn.solve import SAFETY_SECONDS, WALL_TIME_STATUS, solve_problem

#: The certified sublevel is the minimum of V on the box's faces times this (sampling safety).
LEVEL_SAFETY = 0.98


@dataclasses.dataclass(frozen=True)
class StateDependentOptions:
    """Hyper-parameters of the ``cdsp-sd`` stage (sizes per problem; scaled units).

    Attributes:
        demo_points: training states taken evenly from the demonstrations.
        region_points: training states from a Sobol sample of the box (None: 96 in 2-D,
            192 in 3-D).
        spare_points: training slots refilled with the worst pool states after each solve.
        pool_points: Sobol states (another scramble) the cutting planes pick from.
        rounds: cutting-plane rounds (solves) per candidate.
        check_per_axis: the verification grid has ``check_per_axis``^d cell centres (None:
            160 in 2-D, 36 in 3-D).
        margin: the condition is enforced as ``<= -margin I`` at training states.
        smoothing: weight of ``sum_j |M_j - mean M|_F^2`` in the objective.
        max_iter: IPOPT iterations per solve: the budget of a solve (never its wall time, so
            that a slower or busier machine gets the same model).
        max_seconds: wall-clock safety stop of one IPOPT solve [s]: a solve still running
            then is an error (SolverError), never a shorter solve's result.
        n_bases: constant-metric candidates (best reproduction first) the stage starts from
            (0: only the constant-metric candidates, each verified as a state-dependent model).
        region_margin: the default region is the demonstrations' bounding box (goal
            included) enlarged by this fraction of its size per side.
        metric_bandwidth: s of the metric mixture (covariances Sigma_j + s^2 I), scaled units.
        sharpness: rho of the aggregated constraints (see
            :func:`cdsp.learn.problem.state_dependent_problem`).
        group_size: training states per aggregated constraint.
        per_component: enforce the sufficient per-component condition (see
            :func:`cdsp.learn.problem.state_dependent_problem`) instead of the condition itself.
        active_threshold: with ``per_component``, P_k is constrained only at states where
            ``h_k >= active_threshold`` (0: everywhere, the fully per-component condition).
        correction_gain: the reproduction-aware part of the objective (see
            :func:`corrective_samples`): gain kappa of the corrective velocities, scaled units.
        correction_spread: standard deviation of the perturbations of the demonstration
            states, scaled units (0: no corrective samples, plain velocity error).
        correction_copies: perturbed copies of every demonstration sample.
        blends: after the solve, the convex blends ``(1 - t) base + t solution`` (A_k and M_j)
            for these t are verified and compete too (a reproduction-aware line search).
        alternations: accepted convex steps of :func:`sequential_candidates` from the best
            constant-metric candidate (0: no convex steps).
        field_margin: the condition is enforced as ``<= -field_margin I`` in the field step (a
            cushion so that it holds between the sample states too).
        convex_seconds: wall-clock safety stop of the convex scheme per fit [s]: reaching it is
            an error (SolverError); the scheme's budget is ``max_solves``.
        max_solves: convex solves of the sequential scheme per fit (~0.1-0.2 s each, 1.4-3 s
            with their checks on LASA): its budget, so the result does not depend on the machine.
        step_weight: initial weight of the sequential scheme's step penalty (raised x4 when
            a step fails the exact condition, lowered /2 when it passes).
        background_prior: the convex schemes add one broad mixture component (this prior, the
            others scaled by 1 - it) centred at the goal, with a contracting A to start
            (certified by any constant metric): far from the demonstrations it, not the
            widest demonstration component, dominates h, so the demonstration components
            are free to change where they act (0: no background component).
        background_scale: its standard deviation, as a fraction of the box's largest side.
        background_rate: its starting matrix is ``-background_rate gamma I`` (> 1/2: contracting
            at rate gamma in any metric; 1 left far starts of the box more than 0.1 mm from the
            goal after 5 durations).
        min_metric_eigenvalue: lower bound on every M_j in a convex step (the mean M_j has trace d).
        field_ridge: ridge of a convex step's field, towards the current A_k.
    """

    demo_points: int = 100
    region_points: int | None = None
    spare_points: int = 48
    pool_points: int = 16384
    rounds: int = 2
    check_per_axis: int | None = None
    margin: float = 1e-3
    smoothing: float = 1e-3
    max_iter: int = 60
    max_seconds: float = SAFETY_SECONDS
    n_bases: int = 0
    region_margin: float = DEFAULT_REGION_MARGIN
    metric_bandwidth: float = 0.25
    sharpness: float = 500.0
    group_size: int = 16
    per_component: bool = True
    active_threshold: float = 1e-3
    correction_gain: float = 10.0
    correction_spread: float = 0.03
    correction_copies: int = 1
    blends: tuple[float, ...] = ()
    alternations: int = 30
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
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            names = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise ParameterError(f"unknown state-dependent option(s) {unknown}; expected some of {sorted(names)}")
            return cls(**value)
        raise ParameterError(f"expected state-dependent options as a dict or StateDependentOptions, got {value!r}")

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
        for name in ("demo_points", "region_points", "pool_points", "rounds", "check_per_axis", "max_iter",
                     "group_size", "max_solves"):  # fmt: skip
            _check_option(name, getattr(out, name), "a positive integer", integer=True, ok=lambda x: x >= 1)
        for name in ("spare_points", "n_bases", "correction_copies", "alternations"):
            _check_option(name, getattr(out, name), "an integer >= 0", integer=True, ok=lambda x: x >= 0)
        for name in ("metric_bandwidth", "max_seconds", "convex_seconds", "sharpness"):
            _check_option(name, getattr(out, name), "a finite number > 0", ok=lambda x: x > 0)
        _check_option("background_rate", out.background_rate, "a finite number > 0.5", ok=lambda x: x > 0.5)
        for name in ("margin", "smoothing", "region_margin", "active_threshold", "correction_gain",
                     "correction_spread", "min_metric_eigenvalue", "field_ridge", "field_margin", "step_weight",
                     "background_prior", "background_scale"):  # fmt: skip
            _check_option(name, getattr(out, name), "a finite number >= 0", ok=lambda x: x >= 0)
        if not isinstance(out.per_component, (bool, np.bool_)):
            raise ParameterError(f"state-dependent option per_component must be True or False, got {out.per_component!r}")
        accepted = "a sequence of numbers strictly between 0 and 1"
        if isinstance(out.blends, (str, bytes)) or not isinstance(out.blends, (Sequence, np.ndarray)):
            raise ParameterError(f"state-dependent option blends must be {accepted}, got {out.blends!r}")
        for t in out.blends:
            _check_option("blends", t, accepted, ok=lambda x: 0 < x < 1, shown=out.blends)
        return dataclasses.replace(out, blends=tuple(float(t) for t in out.blends))


def _check_option(name: str, value: Any, accepted: str, *, integer: bool = False, ok=lambda x: True, shown=None):
    """ParameterError naming the state-dependent option unless ``value`` is a real (or integer) number passing ``ok``."""
    kind = (int, np.integer) if integer else numbers.Real
    valid = isinstance(value, kind) and not isinstance(value, (bool, np.bool_)) and bool(np.isfinite(value))
    if not (valid and ok(value)):
        raise ParameterError(f"state-dependent option {name} must be {accepted}, got {value if shown is None else shown!r}")


@dataclasses.dataclass
class StateDependentCandidate:
    """A verified (or refused) state-dependent solution."""

    label: str
    mixture: GaussianMixture
    a: np.ndarray
    metric_mixture: GaussianMixture
    metrics: np.ndarray
    verification: dict[str, Any]
    status: str
    iterations: int
    seconds: float

    @property
    def passed(self) -> bool:
        return bool(self.verification["margin"] < 0)


def metric_mixture(mixture: GaussianMixture, bandwidth: float) -> GaussianMixture:
    """The weights of M(z): the field's priors and means, covariances ``Sigma_j + s^2 I``.

    The field's responsibilities switch sharply between narrow components (their covariance
    floor is 0.01 in scaled units), and Mdot grows with the weights' gradients; widened
    covariances bound ``|grad w_j|`` by about ``|z - mu_j| / s^2`` so that the condition
    holds between the sample points too, not only at them.
    """
    widened = mixture.covariances + bandwidth**2 * np.eye(mixture.dim)[None]
    return GaussianMixture(mixture.priors, mixture.means, widened)


def corrective_samples(z: np.ndarray, v: np.ndarray, options: StateDependentOptions, seed: int):
    """The regression data of the ``cdsp-sd`` objective: the demonstrations plus corrective samples.

    Each demonstration state ``z_i`` is perturbed ``correction_copies`` times,
    ``z_i + delta`` with ``delta ~ N(0, correction_spread^2 I)``, and given the target
    velocity ``v_i - correction_gain * delta``: the demonstrated velocity plus a pull back
    onto the demonstration. Fitting these makes the field attract towards the demonstrated
    paths, which is what the swept error area of reproductions rewards; the plain velocity
    error only scores the field *on* the paths, where Euler reproductions do not stay.
    Deterministic for a seed.

    Returns:
        (states, velocities), shape (n (1 + copies), d) each.
    """
    if options.correction_spread <= 0 or options.correction_copies == 0:
        return z, v
    rng = np.random.default_rng(1000 + seed)
    delta = rng.normal(scale=options.correction_spread, size=(options.correction_copies * len(z), z.shape[1]))
    zc = np.vstack([z, np.tile(z, (options.correction_copies, 1)) + delta])
    vc = np.vstack([v, np.tile(v, (options.correction_copies, 1)) - options.correction_gain * delta])
    return zc, vc


def _parameters(built, mixture, weights, states, z, v, gamma, options: StateDependentOptions, ridge, allowance=None):
    k, d = mixture.n_components, z.shape[1]
    h_all = mixture.responsibilities(z)
    phi = (h_all[:, :, None] * z[:, None, :]).reshape(len(z), k * d)
    w, grad_w = responsibilities_and_gradients(weights, states)
    return built.parameters.pack(
        {
            "z": states.T, "h": mixture.responsibilities(states).T, "w": w.T,
            "grad_w": np.transpose(grad_w, (2, 1, 0)), "gram": phi.T @ phi / len(z), "cross": phi.T @ v / len(z),
            "gamma": gamma, "margin": options.margin, "ridge": ridge, "smoothing": options.smoothing,
            "sharpness": options.sharpness, "active": (mixture.responsibilities(states) >= options.active_threshold).T,
            "allowance": np.zeros(-(-len(states) // options.group_size)) if allowance is None else allowance,
        }
    )  # fmt: skip


def _even(n: int, m: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, m)).round().astype(int))


def training_states(z: np.ndarray, box: Box, options: StateDependentOptions, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The fixed training states (demonstration subsample + region Sobol) and the cutting-plane pool.

    Both Sobol samples are scrambled with seeds derived from ``seed`` (deterministic), and
    differ from each other; neither includes a point of the verification grid (cell centres
    of a regular grid; a scrambled Sobol point lands on one with probability zero).
    """
    fixed = np.vstack([z[_even(len(z), options.demo_points)], box.sample(options.region_points, seed=2 * seed + 1)])
    pool = box.sample(options.pool_points, seed=2 * seed + 2)
    return fixed, pool


@functools.lru_cache(maxsize=32)
def _constraints(built):
    """The constraint function g(x, p) of a built problem (cached per problem)."""
    import casadi as ca

    return ca.Function("g", [built.nlp["x"], built.nlp["p"]], [built.nlp["g"]])


def solve_candidate(base, z, v, box: Box, gamma: float, ridge: float, options: StateDependentOptions, seed: int):
    """Cutting-plane solves of the state-dependent problem from a constant-metric ``base``.

    Args:
        base: an object with ``mixture``, ``a`` (K, d, d), ``metric`` (d, d), ``label``.
        z, v: scaled training positions and velocities, shape (n, d).
        box: the region in scaled, goal-centred coordinates.

    Returns:
        (A (K, d, d), metric mixture, metrics (K, d, d), stage record).
    """
    mixture = base.mixture
    weights = metric_mixture(mixture, options.metric_bandwidth)
    k, d = mixture.n_components, z.shape[1]
    fixed, pool = training_states(z, box, options, seed)
    spare = pool[: options.spare_points]
    built = problems.state_dependent_problem(k, k, d, len(fixed) + len(spare), options.group_size,
                                             bool(options.per_component), options.active_threshold > 0)  # fmt: skip
    a, metrics = base.a, np.repeat(base.metric[None], k, axis=0)
    x0 = built.variables.pack({"a": a, "metric_factors": problems.factors_from_metrics(metrics)})
    record: dict[str, Any] = {"problem": "state-dependent", "base": base.label, "n_components": k,
                              "n_points": int(len(fixed) + len(spare)), "rounds": [], "seconds": 0.0, "iterations": 0}
    zc, vc = corrective_samples(z, v, options, seed)
    for _ in range(options.rounds):
        states = np.vstack([fixed, spare])
        params = _parameters(built, mixture, weights, states, zc, vc, gamma, options, ridge)
        # The start (certified) exceeds the aggregated bounds by their conservativeness: allow that much.
        excess = np.asarray(_constraints(built)(x0, params)).ravel()[:-1]
        params = _parameters(built, mixture, weights, states, zc, vc, gamma, options, ridge, np.maximum(excess, 0.0))
        result = solve_problem(built, x0, params, max_iter=options.max_iter, tol=1e-6, max_seconds=options.max_seconds)
        record["seconds"] += result.seconds
        record["iterations"] += result.iterations
        record["status"] = result.status
        if not result.success:
            raise SolverError(
                f"IPOPT did not solve the {built.name} problem: {result.status} after {result.iterations} iterations",
                status=result.status, iterations=result.iterations,
            )  # fmt: skip
        values = built.variables.unpack(result.x)
        a, metrics = values["a"], problems.metrics_from_factors(values["metric_factors"])
        x0 = result.x
        pool_eig = pointwise_max_eigenvalues(pool, mixture, a, weights, metrics, gamma)
        record["rounds"].append({"status": result.status, "iterations": result.iterations,
                                 "pool_max_eig": float(pool_eig.max()), "constraint_violation": result.constraint_violation})
        # Cutting plane: the worst pool states (by the condition) take the spare slots.
        if pool_eig.max() < -0.5 * options.margin or not len(spare):
            break
        spare = pool[np.argsort(pool_eig)[::-1][: len(spare)]]
    return a, weights, metrics, record


def certificate(mixture, a, weights, metrics, gamma, box: Box, options: StateDependentOptions) -> dict[str, Any]:
    """The dense check on the box's grid, and the certified sublevel (scaled units)."""
    return verify_pointwise_condition(mixture, a, weights, metrics, gamma, box, options.check_per_axis,
                                      level_safety=LEVEL_SAFETY)  # fmt: skip


def state_dependent_candidates(
    bases: Sequence[Any], z, v, box: Box, gamma: float, ridge: float, options: StateDependentOptions, seed: int,
    log=lambda message: None,
) -> tuple[list[StateDependentCandidate], list[dict[str, Any]]]:
    """Verified candidates: each base as a constant metric, and its state-dependent solution.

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
    for base in bases[: options.n_bases]:
        try:
            a, weights, metrics, record = solve_candidate(base, z, v, box, gamma, ridge, options, seed)
        except SolverError as exc:
            if exc.status == WALL_TIME_STATUS:  # a safety stop ends the fit: skipping would change the result
                raise
            stages.append({"problem": "state-dependent", "base": base.label, "status": exc.status,
                           "iterations": exc.iterations, "seconds": 0.0})  # fmt: skip
            log(f"state-dependent from {base.label}: {exc.status}, skipped")
            continue
        check = certificate(base.mixture, a, weights, metrics, gamma, box, options)
        record.update(margin=check["margin"], lipschitz_margin=check["lipschitz_margin"], refused=check["margin"] >= 0)
        stages.append(record)
        candidates.append(StateDependentCandidate(f"state-dependent from {base.label}", base.mixture, a, weights,
                                                  metrics, check, record["status"], record["iterations"], record["seconds"]))  # fmt: skip
        constant = np.repeat(base.metric[None], k, axis=0)
        for t in options.blends:  # a line search between the certified start and the solution
            a_t, m_t = (1 - t) * base.a + t * a, (1 - t) * constant + t * metrics
            check_t = certificate(base.mixture, a_t, weights, m_t, gamma, box, options)
            candidates.append(StateDependentCandidate(f"state-dependent from {base.label} (blend {t:g})", base.mixture,
                                                      a_t, weights, m_t, check_t, record["status"], record["iterations"],
                                                      record["seconds"]))  # fmt: skip
            record.setdefault("blend_margins", {})[f"{t:g}"] = check_t["margin"]
        log(f"state-dependent from {base.label}: {record['status']} in {record['iterations']} it "
            f"({record['seconds']:.2f} s), check margin {check['margin']:.3g} on {check['n_checked']} states"
            + (" -> refused" if check["margin"] >= 0 else ""))  # fmt: skip
    convex_base = with_background(bases[0], box, gamma, options) if bases else None
    if options.alternations and bases:
        found, record = sequential_candidates(convex_base, z, v, box, gamma, options, seed, log)
        candidates.extend(found)
        stages.append(record)
    return candidates, stages


@dataclasses.dataclass
class ConvexBase:
    """The start of the convex schemes: a certified constant-metric field (possibly with a background component)."""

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


def sequential_candidates(base, z, v, box: Box, gamma: float, options: StateDependentOptions, seed: int,
                          log=lambda message: None) -> tuple[list[StateDependentCandidate], dict[str, Any]]:  # fmt: skip
    """Convex steps in A_k and M_j together from the certified constant-metric base.

    Each step (:func:`cdsp.learn.metric_sdp.joint_step`) minimises the reproduction-aware
    least-squares objective (:func:`corrective_samples`) plus a step penalty, subject to the
    condition *linearised* at the current pair, with cushion ``field_margin``, at the sample
    states. The exact condition is then evaluated on the sample and the pool: a step that
    meets it (``<= -margin / 2`` on the pool) is accepted and the penalty halved; otherwise it
    is rejected and the penalty raised x4 (a trust region). Violating pool states join the
    sample. Every accepted pair is verified on the dense grid, which no step saw; all that
    pass are returned (at most ``alternations`` accepted steps and ``max_solves`` solves).

    Returns:
        (candidates that passed the dense check, stage record).

    Raises:
        SolverError: the scheme ran past its ``convex_seconds`` safety stop.
    """
    from cdsp.learn.metric_sdp import (
        ConditionEvaluator,
        joint_step,
        least_squares_terms,
    )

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
    exchange, weight, accepted = max(options.spare_points, 1), options.step_weight, 0
    least_squares = least_squares_terms(zc, vc, mixture)
    pool_condition = ConditionEvaluator(pool, mixture, weights)
    gram, cross = least_squares
    objective = lambda a_: float(a_.ravel() @ gram @ a_.ravel() - 2 * cross @ a_.ravel())  # noqa: E731 (+ const)
    while accepted < options.alternations and record["iterations"] < options.max_solves:
        if _now() - started > options.convex_seconds:
            raise SolverError(
                f"the cdsp-sd convex scheme stopped at its safety time limit of {options.convex_seconds:g} s after "
                f"{record['iterations']} of at most {options.max_solves} solves: the machine is far slower or busier "
                "than this fit needs; the fit is refused rather than returning a different, time-limited result "
                "(sd_options convex_seconds= raises the limit)",
                status=WALL_TIME_STATUS, iterations=record["iterations"],
            )  # fmt: skip
        a_new, m_new, status, seconds = joint_step(least_squares, sample, mixture, weights, a, metrics, gamma,
                                                   margin=options.field_margin, step_weight=weight,
                                                   min_eigenvalue=options.min_metric_eigenvalue,
                                                   ridge=options.field_ridge)  # fmt: skip
        record["iterations"] += 1
        entry: dict[str, Any] = {"step_weight": weight, "status": status, "seconds": seconds}
        if a_new is None:
            weight *= 4.0
            record["rounds"].append(entry)
            continue
        # Backtracking along the step: the exact condition on the sample and the pool.
        new_states = pool[:0]
        sample_condition = ConditionEvaluator(sample, mixture, weights)
        for fraction in (1.0, 0.5, 0.25):
            a_try, m_try = a + fraction * (a_new - a), metrics + fraction * (m_new - metrics)
            pool_eig = pool_condition.max_eigenvalues(a_try, m_try, gamma)
            eig = np.concatenate([sample_condition.max_eigenvalues(a_try, m_try, gamma), pool_eig])
            if eig.max() <= -0.5 * options.margin:
                break
            if fraction == 1.0:  # the full step's violators join the sample
                bad = np.argsort(pool_eig)[::-1][:exchange]
                new_states = pool[bad[pool_eig[bad] > -options.field_margin]]
        entry.update(max_eig=float(eig.max()), fraction=fraction)
        sample = np.vstack([sample, new_states])
        if eig.max() > -0.5 * options.margin:
            weight *= 4.0
            entry["accepted"] = False
            record["rounds"].append(entry)
            continue
        a_new, m_new = a_try, m_try
        check = certificate(mixture, a_new, weights, m_new, gamma, box, options)
        entry.update(margin=check["margin"], passed=bool(check["margin"] < 0), accepted=bool(check["margin"] < 0))
        if not entry["passed"]:  # refused by the grid check: a smaller step from the same pair
            weight *= 4.0
            record["rounds"].append(entry)
            continue
        a, metrics, accepted = a_new, m_new, accepted + 1
        weight = weight / 2.0 if fraction == 1.0 else weight * (2.0 if fraction < 0.5 else 1.0)
        entry["objective"] = objective(a)
        if entry["passed"]:
            found.append(StateDependentCandidate(f"convex step {accepted} from {base.label}", mixture, a, weights,
                                                 metrics, check, status, record["iterations"], _now() - started))  # fmt: skip
        record["rounds"].append(entry)
    record["status"] = "certified" if found else "none certified"
    record["seconds"] = _now() - started
    log(f"convex sequential from {base.label}: {len(found)} certified of {accepted} accepted steps, "
        f"{record['iterations']} solves ({record['seconds']:.2f} s)")  # fmt: skip
    return found, record


def _now() -> float:
    import time

    return time.perf_counter()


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
