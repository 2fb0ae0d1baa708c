"""Fitting ``cdsp-warp``: a plain ``cdsp`` field, a warp that straightens what it gets wrong, ``cdsp`` again in the warp.

1. The plain ``cdsp`` fit on the demonstrations (:func:`cdsp.learn.constant_metric.fit.fit_constant_metric`,
   the seed's method) and, with ``trajectory_weight`` > 0, that field refitted to its reproductions
   by the trajectory problem (:mod:`cdsp.learn.constant_metric.shooting`): two base fields.
2. Matching targets (:class:`~cdsp.learn.options.WarpOptions`): ``"reproduction"`` maps every
   demonstration onto a base field's reproduction from its start; a field that reproduces the
   warped demonstrations as well as the base one reproduced the raw ones then retraces the
   demonstrations themselves. ``"lines"`` maps them onto straight lines to the goal.
3. For each base field, the warp ``phi`` by greedy matching (:mod:`cdsp.learn.warp.matching`),
   every step a diffeomorphism.
4. The demonstrations in the warped coordinates (positions through ``phi``, velocities through its
   Jacobian) and a ``cdsp`` fit on them, with the trajectory problem among its candidates: the
   latent field. Its candidates are scored where the model is used, in x (the reproductions
   mapped back by ``phi^-1``: :class:`~cdsp.learn.training_data.ScoringFrame`). Steps 2-4 run
   for the two base fields at once, in two threads (:func:`side_by_side`), unless the warp option
   ``threads`` is 1; the model is the same either way.
5. Of the candidates (each base field with an empty warp when ``keep_plain``, each warped field),
   the one whose reproductions of the training demonstrations (in x) sweep the least error area
   is returned, the rule every ``cdsp`` fit applies to its candidates, provided those
   reproductions end within :data:`CONVERGED` of the goal after :data:`HORIZON` times the
   demonstrations' length and the candidate passes the probe of step 6 (the next one otherwise; if
   none passes the probe, the least-error one that reaches the goal from the training starts).
6. The returned model is run from probe starts all around the goal (:func:`probe_distance`); if it
   does not reach the goal from them in time, steps 1-5 are repeated with a faster contraction
   rate (``refit_rate`` times gamma), and the refit is kept if it does (or ends nearer). With
   ``refit_passed_over``, so are they when it passes but a candidate with less training error was
   passed over for failing the probe; that refit is kept if it passes the probe with less training
   error than the first model.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import threading
import time

import numpy as np
from threadpoolctl import threadpool_limits

from cdsp._arrays import map_rows_of_each
from cdsp.data.warp import GaussianWarp
from cdsp.exceptions import CdspError, CertificateError, FitError, SolverError
from cdsp.learn.constant_metric.fit import fit_constant_metric, refit_primitive
from cdsp.learn.options import FitOptions, WarpOptions
from cdsp.learn.record import FitRecord
from cdsp.learn.scoring import (
    MixtureField,
    baseline_velocity_mse,
    euler_run,
    reproductions,
)
from cdsp.learn.training_data import ScoringFrame, TrainingData
from cdsp.learn.warp.matching import match
from cdsp.metrics import swept_error_area
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.warped import WarpedPrimitive


def fit_warped(data: TrainingData, options: FitOptions, record: FitRecord) -> WarpedPrimitive:
    """A ``cdsp-warp`` primitive (steps 1-6 of the module docstring).

    Raises:
        SolverError, FitError, CertificateError: as the ``cdsp`` fit, for the plain field, or for every
            latent field without ``keep_plain`` (with it, a plain field is returned and
            ``info["latent_fit_error"]`` says why).
    """
    before = dict(record.info)  # the data and hyper-parameters, for a refit's record
    model, distance = _fit_at_rate(data, options, record)
    factor = options.warp.refit_rate
    probe = {"distance_scaled": distance, "within": CONVERGED, "gamma": options.solver.gamma}
    passed_over = [e["candidate"] for e in record.info.get("slow_candidates", []) if "probe_distance_scaled" in e]
    retry = distance <= CONVERGED and bool(passed_over) and options.warp.refit_passed_over
    if distance <= CONVERGED or factor == 1:
        record.log(f"cdsp-warp: from probe starts all around the goal the model ends {distance:.2g} L from it"
                   + ("" if distance <= CONVERGED else f" (more than {CONVERGED:g} L; not refitted: warp option "
                      "refit_rate is 1)"))  # fmt: skip
    if factor == 1 or (distance <= CONVERGED and not retry):
        return _with_probe(model, probe, record)
    gamma = options.solver.gamma * factor
    if retry:
        noun = "field" if len(passed_over) == 1 else "fields"
        record.log(f"cdsp-warp: the {', '.join(passed_over)} {noun}, with less training error, failed the probe: "
                   f"fitted again at gamma {gamma:g}")  # fmt: skip
    else:
        record.log(f"cdsp-warp: {distance:.2g} L from the goal after the probe's time from starts around it (more than "
                   f"{CONVERGED:g} L): fitted again at gamma {gamma:g}")  # fmt: skip
    faster = dataclasses.replace(options, solver=dataclasses.replace(options.solver, gamma=gamma))
    probe.update(refit_gamma=gamma, first_fit_s=record.elapsed(), **({"refit_for": passed_over} if retry else {}))
    try:  # info["gamma"] is the rate fitted; hyper_parameters keep the one asked for (with refit_rate: reproducible)
        refit, refit_distance = _fit_at_rate(data, faster, FitRecord({**before, "gamma": gamma}, record.log, record.started))
    except (SolverError, FitError, CertificateError) as exc:
        record.log(f"the refit at gamma {gamma:g} failed ({exc}); the first model is kept")
        return _with_probe(model, {**probe, "refit_error": str(exc), "kept": "first"}, record)
    if retry:  # the first model passes the probe: the refit must pass it too, with less training error
        better = refit.info["reproduction_sea_scaled"] < model.info["reproduction_sea_scaled"]
        kept = "refit" if refit_distance <= CONVERGED and better else "first"
    else:
        kept = "refit" if refit_distance <= CONVERGED or refit_distance < distance else "first"
    record.log(f"cdsp-warp: the refit at gamma {gamma:g} ends {refit_distance:.2g} L from the goal; the {kept} "
               "model is kept")  # fmt: skip
    probe.update(refit_distance_scaled=refit_distance, kept=kept)
    return _with_probe(refit if kept == "refit" else model, probe, record)


def _with_probe(model: WarpedPrimitive, probe: dict, record: FitRecord) -> WarpedPrimitive:
    """The model with the probe's outcome and the whole fit's time (a refit's included) in its info.

    The model's other entries (candidates, ``match_s``, ``iterations``) are those of the fit that
    made it; a distance that is not finite (a numerical accident: a certified field cannot diverge)
    is stored as None, so the model file stays strict JSON.
    """
    probe = {k: _finite_or_none(v) for k, v in probe.items()}
    info = {**model.info, "probe": probe, "fit_s": record.elapsed()}
    return WarpedPrimitive(latent=model.latent, warp=model.warp, info=info)


def _finite_or_none(value):
    """A distance as the model file stores it: a non-finite float (a numerical accident) as None, strict JSON."""
    return None if isinstance(value, float) and not np.isfinite(value) else value


def _fit_at_rate(data: TrainingData, options: FitOptions, record: FitRecord) -> tuple[WarpedPrimitive, float]:
    """Steps 1-5 of the module docstring at the contraction rate of ``options``: the model and its probe distance."""
    warp_options = options.warp
    seed_options = dataclasses.replace(options, method="cdsp", warp=None)
    latent_options = dataclasses.replace(seed_options, solver=dataclasses.replace(
        seed_options.solver, trajectory_weight=warp_options.trajectory_weight,
        trajectory_nodes=warp_options.trajectory_nodes, trajectory_substeps=warp_options.trajectory_substeps,
        trajectory_iterations=warp_options.trajectory_iterations))  # fmt: skip
    record.log("cdsp-warp: the plain cdsp field (the seed's method)")
    plain = fit_constant_metric(data, seed_options, _sub_record(record), learn_metric=True)

    def from_plain(log) -> _Branch:
        return _warped_candidates("plain", plain, data, latent_options, warp_options, record, log)

    def from_trajectory_refit(log) -> _Branch | None:
        refit = refit_primitive(plain, data, latent_options.solver, "cdsp", log)
        return None if refit is None else _warped_candidates("plain, trajectory", refit, data, latent_options,
                                                             warp_options, record, log)  # fmt: skip

    tasks = [from_plain] + ([from_trajectory_refit] if warp_options.trajectory_weight > 0 else [])
    branches = [b for b in side_by_side(tasks, record.log, warp_options.threads) if b is not None]
    candidates = [c for b in branches for c in b.candidates]
    errors = [str(b.failure) for b in branches if b.failure is not None]
    match_s = sum(b.match_s for b in branches)  # the matchings' own seconds: with two threads they overlap in time
    matched = [b.matched_steps for b in branches]
    if errors:
        record.info["latent_fit_error"] = "; ".join(errors)
    eligible = candidates if warp_options.keep_plain else [c for c in candidates if c[1].warp.n_steps]
    if not eligible:
        if errors:
            raise _last_failure(branches)
        eligible = candidates  # nothing to warp: the plain field is the model
    label, chosen, sea, probed = _least_error_that_converges(eligible, data, record, warp_options.select_by_probe)
    plain_sea = min(c[2] for c in candidates if not c[1].warp.n_steps)
    warped_seas = [c[2] for c in candidates if c[1].warp.n_steps]
    latent_info = chosen.latent.info
    record.info.update(
        selected="warped" if chosen.warp.n_steps else "plain", selected_candidate=label,
        candidates={c[0]: c[2] for c in candidates}, warp_target=warp_options.target,
        warp_steps=chosen.warp.n_steps, warp_margin=float(chosen.warp.step_margins().min(initial=1.0)),
        matched_steps=matched, match_s=match_s, reproduction_sea_scaled=sea,
        plain_reproduction_sea_scaled=plain_sea,
        warped_reproduction_sea_scaled=min(warped_seas) if warped_seas else plain_sea,
        n_components=chosen.n_components, solver_status=latent_info.get("solver_status"),
        iterations=sum(int(c[1].latent.info.get("iterations", 0)) for c in candidates),
        lmi_max_eig=chosen.certified_margin, fit_s=record.elapsed(),
    )  # fmt: skip
    record.info["hyper_parameters"] = {**record.info.get("hyper_parameters", {}), "warp": warp_options.to_dict()}
    record.log(f"selected the {label} field: training SEA (scaled) "
               + ", ".join(f"{c[0]} {c[2]:.4g}" for c in candidates) + f"; fit {record.info['fit_s']:.2f} s")  # fmt: skip
    model = WarpedPrimitive(latent=chosen.latent, warp=chosen.warp, info=record.info)
    return model, probe_distance(model, data) if probed is None else probed


@dataclasses.dataclass
class _Branch:
    """What one base field gives (steps 2-4): its candidates, as ``(label, model, training SEA)``, and the matching.

    Attributes:
        candidates: the base field with the empty warp, then the warped field (unless its latent fit failed).
        failure: why the latent fit failed, if it did.
        match_s: seconds spent in the matching.
        matched_steps: the warp's steps.
    """

    candidates: list[tuple[str, WarpedPrimitive, float]]
    failure: CdspError | None
    match_s: float
    matched_steps: int


def _warped_candidates(label: str, base: PositionPrimitive, data: TrainingData, latent_options: FitOptions,
                       warp_options: WarpOptions, record: FitRecord, log) -> _Branch:  # fmt: skip
    """Steps 2-4 for one base field: the warp onto its reproductions and the latent fit, progress lines to ``log``.

    ``latent_options`` are the latent ``cdsp`` fit's, ``warp_options`` the matching's; ``record`` is
    the whole fit's (read, not changed: its info seeds the latent fit's).
    """
    plain = (label, WarpedPrimitive(latent=base, warp=GaussianWarp.identity(data.dim)), _reproduction_sea(base, data))
    source, target = _matching_points(data, base, warp_options)
    tic = time.perf_counter()
    warp = match(source, target, warp_options)
    branch = _Branch([plain], None, time.perf_counter() - tic, warp.n_steps)
    log(f"cdsp-warp: warp of {warp.n_steps} steps onto the {label} field's reproductions "
        f"(least invertibility margin {warp.step_margins().min(initial=1.0):.3g}); the latent field")  # fmt: skip
    if not warp.n_steps:
        return branch
    try:
        latent = fit_constant_metric(warped_data(data, warp), latent_options, _sub_record(record, log),
                                     learn_metric=True)  # fmt: skip
    except (SolverError, FitError, CertificateError) as exc:
        log(f"the latent fit failed ({exc}); candidate skipped")
        branch.failure = exc
        return branch
    warped = WarpedPrimitive(latent=latent, warp=warp)
    branch.candidates.append((f"warped from {label}", warped, _reproduction_sea(warped, data)))
    return branch


def _last_failure(branches: list[_Branch]) -> CdspError:
    """The last latent fit's error (the one a fit without the plain field raises when every latent fit failed)."""
    return [b.failure for b in branches if b.failure is not None][-1]


class _Abandoned(CdspError):
    """Raised in a helper task at its next progress line once the calling thread's task has failed."""


def side_by_side(tasks, log, threads: int) -> list:
    """Each task's result (``task(log)``), in order; with ``threads`` 2 the tasks after the first run in another thread.

    The fit's numbers do not depend on it: every task works on its own objects, each IPOPT solve
    checks out its own solver (:mod:`cdsp.learn.constant_metric.ipopt`), and the helper thread
    runs with one OpenMP thread like the calling one (threadpoolctl's OpenMP limit holds per
    thread; its BLAS limit, per process). CasADi releases Python's lock while it solves, so two
    solves use both cores. A task's progress lines are held and given to ``log`` after the
    previous task's, on the calling thread, so the log reads the same with one thread or two;
    so do errors: the first task's, in order, is raised once every task has ended. When the
    first task fails (or is interrupted), the others stop at their next progress line, after
    one solve at most.
    """
    if threads < 2 or len(tasks) < 2:
        return [task(log) for task in tasks]
    lines: list[list[str]] = [[] for _ in tasks]
    abandoned = threading.Event()

    def in_helper(task, held: list[str]):
        def hold(line: str) -> None:
            if abandoned.is_set():
                raise _Abandoned("the fit stopped in its other branch; this one is abandoned")
            held.append(line)

        with threadpool_limits(limits=1, user_api="openmp"):
            return task(hold)

    with concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="cdsp-fit") as helper:
        later = [helper.submit(in_helper, task, held) for task, held in zip(tasks[1:], lines[1:], strict=True)]
        try:
            first = tasks[0](log)
        except BaseException:  # the others' results would be thrown away: stop them (leaving the block waits)
            abandoned.set()
            raise
    results = [first]
    for future, held in zip(later, lines[1:], strict=True):
        for line in held:
            log(line)
        results.append(future.result())  # raises what the task raised
    return results


def _least_error_that_converges(candidates, data: TrainingData, record: FitRecord, by_probe: bool = True):
    """The candidate with the least training SEA that reaches the goal in time; else the least SEA.

    A certified field converges from every start, but the certificate's rate (gamma) bounds the
    decay only loosely: on heee (LASA holdout) the warped field with the least training SEA was
    still 0.4 mm (1e-2 L) from the goal after 5 demonstration durations from its own training
    starts. Candidates are tried in order of training SEA; the first whose reproductions of every
    training path are within :data:`CONVERGED` of the goal after :data:`HORIZON` times the path's
    length and, with ``by_probe``, that passes the probe (:func:`probe_distance`: starts all
    around the goal) is returned. If none passes the probe, the first that reaches the goal from
    the training starts is (the fit's step 6 then refits it); if none does, the least SEA.
    ``info["slow_candidates"]`` lists the candidates passed over and the distance each ended at.

    Returns:
        (label, model, training SEA, the model's probe distance or None where it was not run).
    """
    ordered = sorted(candidates, key=lambda c: c[2])
    slow, in_time = [], None
    for label, model, sea in ordered:
        final = _final_distance(model, data)
        if not final <= CONVERGED:  # a NaN distance is not "in time" either
            slow.append({"candidate": label, "final_distance_scaled": _finite_or_none(final)})
            continue
        probe = probe_distance(model, data) if by_probe else None
        if probe is None or probe <= CONVERGED:
            if slow:
                record.info["slow_candidates"] = slow
                record.log("cdsp-warp: passed over, not within {:g} L of the goal in time: {}; the {} field "
                           "instead".format(CONVERGED, ", ".join(_why_slow(s) for s in slow), label))  # fmt: skip
            return label, model, sea, probe
        slow.append({"candidate": label, "probe_distance_scaled": _finite_or_none(probe)})
        in_time = in_time or (label, model, sea, probe)
    if in_time is not None:  # returned although it fails the probe: not passed over
        slow = [entry for entry in slow if entry["candidate"] != in_time[0]]
        if slow:
            record.info["slow_candidates"] = slow
        record.log(f"cdsp-warp: no candidate passes the probe; the {in_time[0]} field, the least training error "
                   "that reaches the goal from the training starts")  # fmt: skip
        return in_time
    record.info["slow_candidates"] = slow
    record.log("cdsp-warp: no candidate reaches the goal in time; the least training error is kept")
    return (*ordered[0], None)


def _why_slow(entry: dict) -> str:
    """One passed-over candidate for the fit log: its label and which test it failed."""
    if "probe_distance_scaled" in entry:
        return f"{entry['candidate']} (from the probe's starts)"
    return f"{entry['candidate']} (from the training starts after {HORIZON}x their length)"


#: A candidate's reproductions must end within this distance of the goal (scaled units: a fraction of
#: the motion's size L; 0.1 mm is 2.5e-3 L on LASA) after ``HORIZON`` times each training path's length.
CONVERGED = 1e-3
HORIZON = 5


def _final_distance(model: PositionPrimitive | WarpedPrimitive, data: TrainingData) -> float:
    """The largest distance to the goal (scaled) of the reproductions from the training starts after HORIZON lengths."""
    starts = np.array([path[0] for path in data.paths])
    return _distance_after(model, data, starts, np.asarray(data.dts)[:, None], HORIZON * max(len(p) for p in data.paths))


def _distance_after(model, data: TrainingData, starts: np.ndarray, dts, steps: int) -> float:
    """The largest distance to the goal (scaled) of Euler runs of the latent field from ``starts`` (in x) after ``steps``."""
    field, warp, origin = _latent_parts(model, data.dim)
    state = warp(starts) - origin
    if steps:
        state = euler_run(field, state, dts, steps)[-1]
    if not np.all(np.isfinite(state)):
        return float("inf")
    return float(np.linalg.norm(warp.inverse(state + origin), axis=1).max())


def probe_distance(model: PositionPrimitive | WarpedPrimitive, data: TrainingData) -> float:
    """The largest distance to the goal (scaled) of runs from probe starts after the time they are given.

    The probe starts lie all around the goal (:func:`_probe_directions`) at half the distance of
    the farthest training start, and are given half of :data:`HORIZON` times the longest
    training path's steps: a motion half as long, at the demonstrations' pace. The training
    starts alone miss what a push or an unseen start meets: in LASA's holdout protocol
    Multi_Models_2's test demonstrations start on the other side of the goal, and are shorter.
    """
    reach = max(float(np.linalg.norm(path[0])) for path in data.paths)
    steps = HORIZON * max(len(path) for path in data.paths) // 2
    return _distance_after(model, data, 0.5 * reach * _probe_directions(data.dim), float(np.mean(data.dts)), steps)


def _probe_directions(dim: int) -> np.ndarray:
    """Unit vectors all around the origin: the directions of the nonzero points of {-2, ..., 2}^d (16 in 2-D, 98 in
    3-D), or the 2d axis directions above 3-D."""
    if dim > 3:
        return np.concatenate([np.eye(dim), -np.eye(dim)])
    grid = np.stack(np.meshgrid(*[np.arange(-2, 3)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    grid = grid[np.any(grid != 0, axis=1)]
    return np.unique(np.round(grid / np.linalg.norm(grid, axis=1, keepdims=True), 12), axis=0)


def _sub_record(record: FitRecord, log=None) -> FitRecord:
    """A record for one inner ``cdsp`` fit: the outer info's data entries, the same log (or ``log``)."""
    return FitRecord({**record.info, "method": "cdsp"}, record.log if log is None else log, time.perf_counter())


def warped_data(data: TrainingData, warp: GaussianWarp) -> TrainingData:
    """The training data in the warped coordinates ``phi(z) - phi(0)``: positions mapped, velocities by the Jacobian."""
    origin = warp.at_origin[0]
    y, jac = warp.with_jacobian(data.z)
    z = y - origin
    v = np.einsum("nij,nj->ni", jac, data.v)
    paths = [warp(path) - origin for path in data.paths]
    frame = ScoringFrame(lambda y: warp.inverse(y + origin), list(data.paths))
    return TrainingData(data.goal, data.length, data.duration, z, v, paths, list(data.dts), baseline_velocity_mse(z, v),
                        frame)


def _latent_parts(model: PositionPrimitive | WarpedPrimitive, dim: int) -> tuple[MixtureField, GaussianWarp, np.ndarray]:
    """A candidate's latent mixture field, its warp (the identity for a plain field) and ``phi(0)``."""
    latent = model.latent if isinstance(model, WarpedPrimitive) else model
    warp = model.warp if isinstance(model, WarpedPrimitive) else GaussianWarp.identity(dim)
    return MixtureField(latent.mixture, latent.a), warp, warp.at_origin[0]


def _reproductions(model: PositionPrimitive | WarpedPrimitive, data: TrainingData) -> list[np.ndarray]:
    """The model's Euler reproductions of the training paths from their starts (scaled units), all at once.

    The field is run as candidates are scored (:func:`cdsp.learn.scoring.reproductions`), in the
    latent coordinates for a warped model, whose states are then mapped back by ``phi^-1``.
    """
    field, warp, origin = _latent_parts(model, data.dim)
    repros = reproductions(field, [warp(path) - origin for path in data.paths], data.dts)
    if repros is None:  # a certified field cannot diverge: a numerical accident, say it plainly
        raise FitError("the cdsp-warp fit is refused: a reproduction of the training demonstrations diverged")
    return map_rows_of_each(lambda y: warp.inverse(y + origin), repros)


def _reproduction_sea(model: PositionPrimitive | WarpedPrimitive, data: TrainingData) -> float:
    """Mean swept error area of the reproductions of the training paths (scaled units)."""
    return float(np.mean([swept_error_area(path, repro) for path, repro in zip(data.paths, _reproductions(model, data), strict=True)]))


def _matching_points(data: TrainingData, plain: PositionPrimitive, options) -> tuple[np.ndarray, np.ndarray]:
    """Source and target points of the matching: every ``sample_every``-th point of each path, and the goal onto itself."""
    every = options.sample_every
    if options.target == "reproduction":
        targets = _reproductions(plain, data)
    else:
        targets = [_line(path) for path in data.paths]
    origin = np.zeros((1, data.dim))
    source = np.concatenate([path[::every] for path in data.paths] + [origin])
    target = np.concatenate([t[::every] for t in targets] + [origin])
    return source, target


def _line(path: np.ndarray) -> np.ndarray:
    """The straight line from the path's start to the goal (0), at each point's fraction of the arc length."""
    lengths = np.linalg.norm(np.diff(path, axis=0), axis=1)
    total = float(lengths.sum())
    s = np.concatenate([[0.0], np.cumsum(lengths)]) / (total if total > 0 else 1.0)
    return path[0] * (1.0 - s)[:, None]
