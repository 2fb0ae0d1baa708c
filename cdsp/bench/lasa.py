"""The LASA handwriting benchmark: fit, reproduce and score every (motion, method) pair.

Protocols (``docs/benchmarks.md#lasa-handwriting``):

- ``"all"``: train on the 7 demonstrations, reproduce from each of their starts;
- ``"holdout"``: train on demonstrations 1-4 (indices 0-3), reproduce demonstrations 5-7
  (indices 4-6) from their starts.

Scores follow :mod:`cdsp.bench.evaluation`. Tasks run in parallel worker processes
(``jobs``, default 2: the two cores of the reference machine), each pinned to one BLAS /
OpenMP thread so that parallel tasks do not compete for cores. With ``out_dir`` the run
keeps each finished task in ``out_dir/tasks/`` as it finishes (:mod:`cdsp.bench.journal`:
a stopped run resumes with ``resume=True``) and writes ``results.json`` (atomically),
``grid_<method>.png`` and ``metrics.png``. :func:`register` adds ``cdsp bench lasa``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.bench.anchors import LASA_ALL_ANCHORS
from cdsp.bench.commands import DEFAULT_JOBS, PROTOCOLS  # declared with the CLI options
from cdsp.bench.evaluation import (
    CONVERGENCE_HORIZON,
    CONVERGENCE_TOL,
    REGION_STARTS,
    evaluate_primitive,
    evaluate_region_starts,
)
from cdsp.bench.figures import DistancePanel, MotionPanel, bounding_box, sample_field
from cdsp.data.demonstration import Demonstration
from cdsp.datasets.lasa import load_lasa, resolve_shapes
from cdsp.exceptions import CdspError, ParameterError, RegionWarning
from cdsp.methods import CERTIFIED, NAMES

HOLDOUT_TRAIN = 4
"""Under protocol ``"holdout"``, demonstrations ``[:4]`` train and the rest test."""

#: Figures the benchmark writes in its output folder (glob patterns).
FIGURES: tuple[str, ...] = ("grid_*.png", "distance_*.png", "metrics.png")

# Entries of primitive.info longer than this are left out of the records.
_MAX_INFO_LIST = 64


@dataclasses.dataclass(frozen=True)
class TaskResult:
    """What one (motion, method) task hands back to the runner.

    Attributes:
        record: The JSON-able result record (see :func:`run_task`).
        panel: Data for the motion's panel in the method's grid figure.
        distance: For state-dependent models, the squared-distance diagnostic's panel.
    """

    record: dict[str, Any]
    panel: MotionPanel
    distance: DistancePanel | None = None


def split_demos(
    demos: Sequence[Demonstration], protocol: str
) -> tuple[list[Demonstration], list[Demonstration]]:
    """Split a motion's demonstrations into training and test sets for a protocol.

    Args:
        demos: The motion's demonstrations (7 for LASA).
        protocol: ``"all"`` (train and test on every demonstration) or ``"holdout"``
            (train on ``demos[:4]``, test on ``demos[4:]``).

    Returns:
        ``(train, test)``.

    Raises:
        ParameterError: Unknown protocol, or too few demonstrations for ``"holdout"``.
    """
    demos = list(demos)
    if protocol == "all":
        return demos, demos
    if protocol == "holdout":
        if len(demos) <= HOLDOUT_TRAIN:
            raise ParameterError(
                f"protocol 'holdout' needs more than {HOLDOUT_TRAIN} demonstrations, "
                f"got {len(demos)}"
            )
        return demos[:HOLDOUT_TRAIN], demos[HOLDOUT_TRAIN:]
    raise ParameterError(f"expected protocol in {PROTOCOLS}, got {protocol!r}")


def run_task(
    shape: str,
    method: str,
    protocol: str = "all",
    fit_options: Mapping[str, Any] | None = None,
) -> TaskResult:
    """Fit one method on one LASA motion, reproduce the test demonstrations and score them.

    A fit that raises is recorded (``"error"`` holds the message; metrics are None and
    ``converged`` is false) rather than aborting the benchmark.

    Args:
        shape: LASA motion name.
        method: ``"cdsp"``, ``"cdsp-sd"``, ``"seds"`` or ``"gmr"``.
        protocol: ``"all"`` or ``"holdout"``.
        fit_options: Extra keyword arguments for :func:`cdsp.fit` (``n_components``,
            ``gamma``, ``seed``, ...).

    Returns:
        The :class:`TaskResult`. Its record holds ``shape, method, protocol, n_train,
        n_test, sea, vrmse, dtwd, final_dist_max, converged, fit_s, lmi_max_eig,
        n_components, solver_status, iterations, error``, per-demonstration lists,
        rollout cost and the small entries of ``primitive.info``. ``cdsp-sd`` records also
        hold ``certified_margin``, ``lipschitz_margin``, ``certified_box``, ``certified_level``,
        ``state_dependent`` (whether the selected metric varies), ``starts_in_region`` (test
        starts inside the certified region), ``demo_region_warnings`` (test reproductions
        that were outside it at some step) and the :func:`~cdsp.bench.evaluation.evaluate_region_starts` counts.
    """
    from cdsp import learn  # the learning engine, looked up at call time

    fit_options = dict(fit_options or {})
    demos = load_lasa(shape)
    train, test = split_demos(demos, protocol)
    record: dict[str, Any] = {
        "shape": shape,
        "method": method,
        "protocol": protocol,
        "n_train": len(train),
        "n_test": len(test),
        "sea": None,
        "vrmse": None,
        "dtwd": None,
        "final_dist_max": None,
        "converged": False,
        "fit_s": None,
        "lmi_max_eig": None,
        "n_components": None,
        "solver_status": None,
        "iterations": None,
        "error": None,
    }
    demo_paths = tuple(np.asarray(d.x) for d in demos)
    goal = np.asarray(demos[0].goal)
    tic = time.perf_counter()
    try:
        primitive = learn.fit(train, method=method, **fit_options)
    except Exception as exc:  # noqa: BLE001 -- a failed fit is a result, not a crash
        record["fit_s"] = time.perf_counter() - tic
        record["error"] = _describe(exc)
        for attribute in ("status", "iterations", "worst_eigenvalue"):
            if hasattr(exc, attribute):
                key = "solver_status" if attribute == "status" else attribute
                record[key] = getattr(exc, attribute)
        panel = MotionPanel(shape, demo_paths, (), goal, note="fit failed", failed=True)
        return TaskResult(record, panel)
    record["fit_s"] = time.perf_counter() - tic
    info = dict(getattr(primitive, "info", {}) or {})
    record["n_components"] = int(primitive.n_components)
    record["solver_status"] = _first(info, "solver_status", "status", "return_status")
    record["iterations"] = _first(info, "iterations", "iter_count", "n_iterations")
    record["lmi_max_eig"] = _certified_margin(primitive)
    state_dependent = hasattr(primitive, "certified_region")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RegionWarning)
            evaluation = evaluate_primitive(primitive, test)
        if state_dependent:
            record.update(_region_record(primitive, test, info, caught))
    except CdspError as exc:
        record["error"] = f"evaluation failed: {_describe(exc)}"
        panel = MotionPanel(shape, demo_paths, (), goal, note="evaluation failed", failed=True)
        return TaskResult(record, panel)
    record.update(evaluation.metrics())
    record["info"] = _small_info(info)
    field = sample_field(primitive, bounding_box(demo_paths))
    panel = MotionPanel(
        title=shape,
        demos=demo_paths,
        reproductions=evaluation.reproductions,
        goal=np.asarray(primitive.goal),
        field=field,
        note=panel_note(record),
        failed=not evaluation.converged,
    )
    distance = None
    if state_dependent:
        distance = DistancePanel(
            title=shape,
            t=tuple(d.t for d in test),
            euclidean=tuple(np.sum((d.x - primitive.goal) ** 2, axis=1) for d in test),
            generalised=tuple(np.asarray(primitive.generalised_squared_distance(d.x)) for d in test),
        )
    return TaskResult(record, panel, distance)


def panel_note(record: Mapping[str, Any]) -> str:
    """The line under a motion's title in its grid panel, e.g. ``"SEA 137 mm²"``."""
    if not _finite(record.get("sea")):
        return "evaluation failed" if record.get("error") else "SEA -"
    return f"SEA {float(record['sea']):.0f} mm²" + ("" if record.get("converged") else "  not converged")


def _region_record(primitive: Any, test: Sequence[Demonstration], info: Mapping[str, Any], caught) -> dict[str, Any]:
    """The certificate's entries of a ``cdsp-sd`` record, and its region's random starts."""
    steps = CONVERGENCE_HORIZON * (max(d.n_samples for d in test) - 1)
    dt = float(np.mean([d.mean_dt for d in test]))
    out = {
        "certified_margin": float(primitive.certified_margin),
        "lipschitz_margin": info.get("lipschitz_margin"),
        "certified_box": primitive.certified_region.box.to_dict(),
        "certified_level": None if primitive.certified_region.is_global else primitive.certified_region.level,
        "certified_scope": primitive.certified_region.scope,
        "state_dependent": info.get("state_dependent"),
        "starts_in_region": int(np.sum(primitive.in_certified_region(np.array([d.x[0] for d in test])))),
        "demo_region_warnings": sum(issubclass(w.category, RegionWarning) for w in caught),
    }
    out.update(evaluate_region_starts(primitive, dt, steps, n_starts=REGION_STARTS))
    return out


def run_lasa_benchmark(
    shapes: Sequence[str] | None = None,
    methods: Sequence[str] = NAMES,
    *,
    protocol: str = "all",
    out_dir: str | os.PathLike | None = None,
    jobs: int = DEFAULT_JOBS,
    fit_options: Mapping[str, Any] | None = None,
    figures: bool = True,
    progress: bool = True,
    resume: bool = False,
    executor: Any = None,
) -> dict[str, Any]:
    """Run the LASA benchmark and (optionally) write its results and figures.

    Args:
        shapes: LASA motions (case-insensitive); None runs all 30.
        methods: Methods to compare, from :data:`cdsp.methods.NAMES`.
        protocol: ``"all"`` or ``"holdout"``.
        out_dir: Folder for ``tasks/``, ``results.json``, ``grid_<method>.png`` and
            ``metrics.png`` (created if missing); None writes nothing.
        jobs: Worker processes; 1 runs every task in this process.
        fit_options: Extra keyword arguments for :func:`cdsp.fit`, the same for every task.
        figures: Draw the figures (only with ``out_dir``, once every task is finished).
        progress: Show a progress bar and one line per finished task on stderr.
        resume: Reuse the finished tasks in ``out_dir/tasks/`` of a stopped run of the same
            configuration (:class:`~cdsp.bench.journal.Journal`).
        executor: Where the tasks run: ``"pool"`` (default), ``"ray"`` or a Ray address
            (:mod:`cdsp.executor`); the results do not depend on it.

    Returns:
        The results document: ``{"protocol", "config", "results", "summary", "complete",
        "missing", "wall_s"}``, as written to ``results.json`` (with NaN / inf as None).

    Raises:
        DemonstrationError: Unknown shape.
        ParameterError: Unknown method or protocol, ``jobs < 1``, or ``resume`` and ``out_dir``
            holds a run of another configuration.
        BenchmarkInterrupted: SIGINT / SIGTERM; ``results.json`` then holds what finished.
    """
    from cdsp.bench.journal import Journal, run_identity, run_journaled
    from cdsp.bench.runner import stop_on_signals

    shapes = resolve_shapes(shapes)
    methods = _check_methods(methods)
    if protocol not in PROTOCOLS:
        raise ParameterError(f"expected protocol in {PROTOCOLS}, got {protocol!r}")
    if jobs < 1:
        raise ParameterError(f"expected jobs >= 1, got {jobs}")
    fit_options = dict(fit_options or {})
    tasks = [(shape, method) for shape in shapes for method in methods]
    settings = {"shapes": shapes, "methods": methods, "protocol": protocol, "fit_options": fit_options}
    journal = Journal(out_dir, run_identity("lasa", settings), [task_id(*task) for task in tasks],
                      resume=resume, outputs=FIGURES, progress=progress)  # fmt: skip

    def build(records: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "protocol": protocol,
            "config": _config(shapes, methods, protocol, jobs, fit_options, journal.started),
            "results": records,
            "summary": summarize(records, methods),
        }

    with stop_on_signals():
        document = run_journaled(
            journal, _guarded_task, [(shape, method, protocol, fit_options) for shape, method in tasks], build,
            store=_stored, jobs=jobs, progress=progress, desc=f"lasa/{protocol}",
            describe=lambda result: format_task_line(result.record), executor=executor,
        )  # fmt: skip
        if journal.out is not None and figures:
            _write_figures(journal.out, _finished(journal, tasks), shapes, methods, document["summary"], protocol)
    return document


def _run_cli(args: argparse.Namespace) -> int:
    options: dict[str, Any] = {"seed": args.seed}
    if args.components is not None:
        options["n_components"] = args.components
    if args.gamma is not None:
        options["gamma"] = args.gamma
    document = run_lasa_benchmark(
        args.shapes,
        args.methods,
        protocol=args.protocol,
        out_dir=args.out,
        jobs=args.jobs,
        fit_options=options,
        figures=not args.no_figures,
        progress=not args.quiet,
        resume=args.resume,
        executor=args.executor,
    )
    n_shapes = len(document["config"]["shapes"])
    print(
        f"LASA protocol {args.protocol}, {n_shapes} motion(s), "
        f"{len(args.methods)} method(s), {document['wall_s']:.1f} s"
    )
    print(format_table(document))
    written = ["results.json"]
    if not args.no_figures:
        written += [f"grid_{method}.png" for method in args.methods] + ["metrics.png", "sea_per_motion.png"]
        if "gmr" in args.methods and any(method in CERTIFIED for method in args.methods):
            written.append("grid_best_certified_vs_gmr.png")
    print(f"wrote {', '.join(str(args.out / name) for name in written)}")
    return 0


def task_id(shape: str, method: str) -> str:
    """The name of a (motion, method) task in the run's journal, e.g. ``"Angle.cdsp"``."""
    return f"{shape}.{method}"


def summarize(records: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Aggregate per-motion records into the per-method summary of ``results.json``.

    Means are over the motions whose fit succeeded; a motion whose score is not finite
    (a diverged reproduction) makes that mean None. ``converged_all`` is true only if
    every motion of the method was fitted and converged.

    Args:
        records: Result records of :func:`run_task`.
        methods: Methods to summarise, in order.

    Returns:
        ``{method: {"sea", "vrmse", "dtwd", "final_dist_max", "median_fit_s",
        "max_fit_s", "converged_all", "n_converged", "n_motions", "n_failed",
        "lmi_max_eig_max"}}``, plus for ``cdsp-sd`` ``"certified_margin_max"``,
        ``"region_starts_converged"`` and ``"region_starts"`` (summed over the motions) and
        ``"n_state_dependent"`` (motions whose selected metric varies with the state).
    """
    summary: dict[str, Any] = {}
    for method in methods:
        mine = [r for r in records if r["method"] == method]
        ok = [r for r in mine if r.get("error") is None]
        entry: dict[str, Any] = {}
        for key in ("sea", "vrmse", "dtwd", "final_dist_max"):
            entry[key] = _mean([r[key] for r in ok])
        fits = [r["fit_s"] for r in ok if r.get("fit_s") is not None]
        entry["median_fit_s"] = statistics.median(fits) if fits else None
        entry["max_fit_s"] = max(fits) if fits else None
        n_converged = sum(bool(r.get("converged")) for r in mine)
        entry["converged_all"] = bool(mine) and n_converged == len(mine)
        entry["n_converged"] = n_converged
        entry["n_motions"] = len(mine)
        entry["n_failed"] = len(mine) - len(ok)
        eigs = [r["lmi_max_eig"] for r in ok if _finite(r.get("lmi_max_eig"))]
        entry["lmi_max_eig_max"] = max(eigs) if eigs else None
        if any("certified_margin" in r for r in ok):
            margins = [r["certified_margin"] for r in ok if _finite(r.get("certified_margin"))]
            entry["certified_margin_max"] = max(margins) if margins else None
            entry["region_starts_converged"] = sum(int(r.get("region_starts_converged") or 0) for r in ok)
            entry["region_starts"] = sum(int(r.get("region_starts") or 0) for r in ok)
            entry["n_state_dependent"] = sum(bool(r.get("state_dependent")) for r in ok)
            entry["demo_starts_in_region"] = sum(int(r.get("starts_in_region") or 0) for r in ok)
            entry["demo_starts"] = sum(int(r.get("n_test") or 0) for r in ok)
        summary[method] = entry
    return summary


def format_table(document: Mapping[str, Any]) -> str:
    """Format the per-method summary of a results document as a fixed-width text table.

    Column headers carry the units (positions in mm, times in s); the values are bare numbers.

    Args:
        document: The dict returned by :func:`run_lasa_benchmark` (or read from
            ``results.json``).

    Returns:
        The table, one line per method, without a trailing newline.
    """
    header = (
        f"{'method':<9} {'mean SEA [mm^2]':>15} {'mean vRMSE [mm/s]':>17} {'mean DTWD [mm]':>14} "
        f"{'median fit [s]':>14} {'max fit [s]':>11} {'converged':>9}"
    )
    lines = [header, "-" * len(header)]
    for method, entry in document["summary"].items():
        failed = f"  ({entry['n_failed']} failed)" if entry.get("n_failed") else ""
        lines.append(
            f"{method:<9} {_fmt(entry['sea'], '.1f'):>15} {_fmt(entry['vrmse'], '.2f'):>17} "
            f"{_fmt(entry['dtwd'], '.1f'):>14} {_fmt(entry['median_fit_s'], '.2f'):>14} "
            f"{_fmt(entry['max_fit_s'], '.2f'):>11} "
            f"{str(entry['n_converged']) + '/' + str(entry['n_motions']):>9}{failed}"
        )
    return "\n".join(lines)


def format_task_line(record: Mapping[str, Any]) -> str:
    """One line describing a finished task, for the progress output."""
    head = f"{record['shape']:<16} {record['method']:<9}"
    if record.get("error"):
        return f"{head} FAILED after {_fmt(record.get('fit_s'), '.2f', ' s')}: {record['error']}"
    return (
        f"{head} SEA {_fmt(record['sea'], '8.1f')}  DTWD {_fmt(record['dtwd'], '8.1f')}  "
        f"vRMSE {_fmt(record['vrmse'], '6.2f')}  fit {_fmt(record['fit_s'], '6.2f', ' s')}  "
        f"K {record['n_components']}  lmi {_fmt(record['lmi_max_eig'], '.2e')}  "
        f"{'converged' if record['converged'] else 'NOT converged'}"
        f" (final {_fmt(record['final_dist_max'], '.2g')})  {record.get('solver_status')}"
        + (
            f"  margin {_fmt(record['certified_margin'], '.2e')}, region starts "
            f"{record.get('region_starts_converged')}/{record.get('region_starts')} converged"
            if "certified_margin" in record else ""
        )
    )


# --------------------------------------------------------------------------- running


def _stored(task: str, result: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A finished task as the journal keeps it: its record and its figure panels as arrays."""
    if isinstance(result, BaseException):  # _guarded_task records its own failures: a bug
        raise result
    arrays: dict[str, np.ndarray] = {
        "goal": np.asarray(result.panel.goal, dtype=float),
        "note": np.asarray(result.panel.note),
        "failed": np.asarray(bool(result.panel.failed)),
    }
    for i, path in enumerate(result.panel.reproductions):
        arrays[f"reproduction_{i}"] = np.asarray(path, dtype=float)
    field = result.panel.field
    if field is not None:
        arrays.update(field_xs=field.xs, field_ys=field.ys, field_u=field.u, field_v=field.v)
    if result.distance is not None:
        for i, (t, euclidean, generalised) in enumerate(
            zip(result.distance.t, result.distance.euclidean, result.distance.generalised)
        ):
            arrays.update({f"distance_t_{i}": t, f"distance_euclidean_{i}": euclidean,
                           f"distance_generalised_{i}": generalised})  # fmt: skip
    return result.record, arrays


def _finished(journal: Any, tasks: Sequence[tuple[str, str]]) -> dict[tuple[str, str], TaskResult]:
    """The finished tasks of a journal with their panels, read back from what it stored."""
    from cdsp.bench.figures import FieldSamples

    out: dict[tuple[str, str], TaskResult] = {}
    for shape, method in tasks:
        name = task_id(shape, method)
        if not journal.has(name):
            continue
        arrays = journal.arrays(name) or {}
        demos = tuple(np.asarray(d.x) for d in load_lasa(shape))
        count = sum(key.startswith("reproduction_") for key in arrays)
        field = None
        if "field_u" in arrays:
            field = FieldSamples(arrays["field_xs"], arrays["field_ys"], arrays["field_u"], arrays["field_v"])
        record = journal.record(name)
        note = str(arrays.get("note", "")) if record.get("error") else panel_note(record)  # with its unit
        panel = MotionPanel(
            title=shape, demos=demos, reproductions=tuple(arrays[f"reproduction_{i}"] for i in range(count)),
            goal=arrays.get("goal", np.asarray(load_lasa(shape)[0].goal)), field=field,
            note=note, failed=bool(arrays.get("failed", True)),
        )  # fmt: skip
        n_distance = sum(key.startswith("distance_t_") for key in arrays)
        distance = None
        if n_distance:
            distance = DistancePanel(
                title=shape,
                t=tuple(arrays[f"distance_t_{i}"] for i in range(n_distance)),
                euclidean=tuple(arrays[f"distance_euclidean_{i}"] for i in range(n_distance)),
                generalised=tuple(arrays[f"distance_generalised_{i}"] for i in range(n_distance)),
            )
        out[(shape, method)] = TaskResult(record, panel, distance)
    return out


def redraw(run: Any, out: Path) -> list[Path]:
    """Draw a finished run's figures again into ``out`` from what it stored (:func:`cdsp.bench.figures.redraw_figures`)."""
    settings = run.settings
    shapes, methods, protocol = list(settings["shapes"]), list(settings["methods"]), settings["protocol"]
    tasks = [(shape, method) for shape in shapes for method in methods]
    return _write_figures(out, _finished(run, tasks), shapes, methods, run.document["summary"], protocol)


def _guarded_task(
    shape: str, method: str, protocol: str, fit_options: Mapping[str, Any]
) -> TaskResult:
    """:func:`run_task`, with an unexpected error after the fit recorded instead of raised.

    One broken task must not throw away a long benchmark run; the record keeps the
    error's type and message and counts as failed.
    """
    try:
        return run_task(shape, method, protocol, fit_options)
    except Exception as exc:  # noqa: BLE001 -- reported in the record and the summary
        record = {
            "shape": shape, "method": method, "protocol": protocol, "sea": None,
            "vrmse": None, "dtwd": None, "final_dist_max": None, "converged": False,
            "fit_s": None, "lmi_max_eig": None, "n_components": None, "solver_status": None,
            "iterations": None, "error": f"task failed: {_describe(exc)}",
        }  # fmt: skip
        demos = load_lasa(shape)
        panel = MotionPanel(shape, tuple(d.x for d in demos), (), np.asarray(demos[0].goal),
                            note="task failed", failed=True)  # fmt: skip
        return TaskResult(record, panel)


def _write_figures(
    out: Path,
    finished: Mapping[tuple[str, str], TaskResult],
    shapes: Sequence[str],
    methods: Sequence[str],
    summary: Mapping[str, Any],
    protocol: str,
) -> list[Path]:
    from cdsp.bench.figures import (
        plot_distance_grid,
        plot_metric_bars,
        plot_motion_grid,
        plot_sea_per_motion,
    )

    written = []
    for method in methods:
        panels = [finished[(shape, method)].panel for shape in shapes]
        entry = summary[method]
        title = (
            f"LASA, {method}, protocol {protocol}: reproductions of the test demonstrations from their starts\n"
            f"mean SEA {_fmt(entry['sea'], '.1f')} mm², converged {entry['n_converged']}/{entry['n_motions']}; "
            "positions x, y in mm"
        )
        written.append(plot_motion_grid(panels, out / f"grid_{method}.png", title=title, unit="mm"))
    written.append(plot_metric_bars(summary, out / "metrics.png", title=f"LASA, protocol {protocol}: "
                                    f"means over {len(shapes)} motion(s) per method (fit time: median)"))  # fmt: skip
    best = _best_certified(methods, summary)
    if best is not None and "gmr" in methods:
        panels = [dataclasses.replace(finished[(shape, best)].panel, comparison=finished[(shape, "gmr")].panel.reproductions)
                  for shape in shapes]  # fmt: skip
        title = (f"LASA, protocol {protocol}: the best certified method of the run ({best}, mean SEA "
                 f"{_fmt(summary[best]['sea'], '.1f')} mm²) beside unconstrained GMR (mean SEA "
                 f"{_fmt(summary['gmr']['sea'], '.1f')} mm², no guarantee); positions x, y in mm")  # fmt: skip
        written.append(plot_motion_grid(panels, out / "grid_best_certified_vs_gmr.png", title=title, unit="mm",
                                        labels=(f"{best} reproductions", "gmr reproductions")))  # fmt: skip
    sea = {method: {shape: finished[(shape, method)].record.get("sea") for shape in shapes} for method in methods}
    if protocol == "all":
        sea.update({name: {shape: scores.get(shape) for shape in shapes} for name, scores in LASA_ALL_ANCHORS.items()})
    written.append(plot_sea_per_motion(sea, out / "sea_per_motion.png",
                                       title=f"LASA, protocol {protocol}: SEA per motion"
                                       + (" (LPV-DS and Euclideanizing Flows: measured by an independent evaluator)"
                                          if protocol == "all" else "")))  # fmt: skip
    for method in methods:
        distances = [finished[(shape, method)].distance for shape in shapes]
        if any(d is not None for d in distances):
            written.append(plot_distance_grid(
                [d for d in distances if d is not None], out / f"distance_{method}.png",
                title=f"LASA, {method}: squared distance to the goal along the test demonstrations, "
                "each over its start value (dimensionless)",
            ))  # fmt: skip
    return written


# --------------------------------------------------------------------------- helpers


def _best_certified(methods: Sequence[str], summary: Mapping[str, Any]) -> str | None:
    """The certified method of the run with the least mean SEA (None without a scored one)."""
    scored = [m for m in methods if m in CERTIFIED and _finite(summary.get(m, {}).get("sea"))]
    return min(scored, key=lambda m: float(summary[m]["sea"])) if scored else None


def _check_methods(methods: Sequence[str]) -> list[str]:
    methods = list(dict.fromkeys(methods))
    unknown = [m for m in methods if m not in NAMES]
    if unknown or not methods:
        raise ParameterError(f"expected methods from {NAMES}, got {methods!r}")
    return methods


def _config(
    shapes: Sequence[str],
    methods: Sequence[str],
    protocol: str,
    jobs: int,
    fit_options: Mapping[str, Any],
    started: str,
) -> dict[str, Any]:
    import casadi

    import cdsp

    train = "demos 0-6" if protocol == "all" else f"demos 0-{HOLDOUT_TRAIN - 1}"
    test = "demos 0-6" if protocol == "all" else f"demos {HOLDOUT_TRAIN}-6"
    return {
        "benchmark": "lasa",
        "shapes": list(shapes),
        "methods": list(methods),
        "protocol": protocol,
        "train": train,
        "test": test,
        "fit_options": dict(fit_options),
        "jobs": jobs,
        "reproduction": "explicit Euler at each test demonstration's mean dt, n samples",
        "convergence": f"within {CONVERGENCE_TOL} mm of the goal after {CONVERGENCE_HORIZON}x "
        "the demonstration's length",
        "dtw_step": 10,
        "started_utc": started,
        "cdsp_version": str(getattr(cdsp, "__version__", "unknown")),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "casadi": casadi.__version__,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def _certified_margin(primitive: Any) -> float | None:
    try:
        value = primitive.certified_margin
    except (AttributeError, NotImplementedError):
        return None
    return float(value) if _finite(value) else None


def _small_info(info: Mapping[str, Any]) -> dict[str, Any]:
    """Keep the scalar and short entries of ``primitive.info`` (drop big arrays)."""
    from cdsp.io import to_jsonable

    kept: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, np.ndarray) and value.size > _MAX_INFO_LIST:
            continue
        if isinstance(value, (list, tuple)) and len(value) > _MAX_INFO_LIST:
            continue
        try:
            kept[str(key)] = to_jsonable(value)
        except ParameterError:  # a value JSON cannot hold: kept as its repr
            kept[str(key)] = repr(value)
    return kept


def _first(info: Mapping[str, Any], *keys: str) -> Any:
    for key in keys:
        if key in info:
            return info[key]
    return None


def _describe(exc: BaseException) -> str:
    message = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {message}" if message else type(exc).__name__


def _finite(value: Any) -> bool:
    try:
        return value is not None and bool(np.isfinite(float(value)))
    except (TypeError, ValueError):
        return False


def _mean(values: Sequence[Any]) -> float | None:
    if not values:
        return None
    numbers = [float(v) if v is not None else np.nan for v in values]
    return float(np.mean(numbers)) if all(np.isfinite(numbers)) else None


def _fmt(value: Any, spec: str, unit: str = "") -> str:
    if not _finite(value):
        return "-" if value is None else str(value)
    return f"{float(value):{spec}}{unit}"

