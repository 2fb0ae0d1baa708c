"""The synthetic orientation benchmark: cdsp against the Cartesian quaternion DMP.

For each of the 50 fixed-seed motions of :mod:`cdsp.datasets.synthetic_orientation`:

- cdsp learns one orientation primitive from the motion's demonstrations, with its time law
  (the default; :mod:`cdsp.timing.time_law`) coupled to the nominal reproduction;
  ``cdsp-uncoupled`` is the same fit with the time law alone, ``cdsp-untimed`` without a
  time law (the field's own speed);
- the DMP (``movement-primitives``) imitates one trajectory, so it is fitted on the mean
  demonstration (the demonstrations averaged sample by sample in the tangent space at the
  goal), the natural way to give a one-trajectory method several demonstrations.

All reproduce each demonstration from its start on the demonstration's clock (the DMP and
the time law are given its duration), and all start from 20 perturbed orientations (the mean
start turned by 0.2-0.5 rad about a random axis), scored against the mean demonstration. Metrics (``docs/benchmarks.md#orientation``):
mean log quaternion error ``2 |log(q1 conj(q2))|`` over the time-aligned samples, the final
orientation error (cdsp: run until converged, and how long that took relative to the
motion's duration; the DMP: after three times the duration), the largest ``| |q| - 1 |``,
and the fit time. cdsp is also run from 100 random orientations until it converges. How
hard a method turns to join the demonstrated motion from a perturbed start is its peak
angular speed there, relative to the mean demonstration's peak (``perturbed_peak_speed``).

The time-aligned error counts timing as well as the path. To tell the two apart, every
reproduction is also scored by :func:`cdsp.metrics.orientation_path_error` (the mean angle
after dynamic time warping): the "path" errors.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError, UsageError
from cdsp.metrics import orientation_path_error
from cdsp.spaces import quaternion as quat

METHODS = ("cdsp", "cdsp-uncoupled", "cdsp-untimed", "dmp")
N_PERTURBED = 20
N_RANDOM = 100
FINAL_HORIZON = 3  # the DMP's final error after this many times the motion's duration
FINAL_CAP = 200  # cdsp runs until converged, for at most this many times the motion's length
CONVERGENCE_TOL = 1e-3  # [rad]
FIGURE_MOTIONS = 4
#: Figures the benchmark writes in its output folder.
FIGURES = ("quaternions.png", "errors.png")


def mean_demonstration(demos: Sequence[Any], goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample-by-sample mean of demonstrations in the tangent space at ``goal``: ``(t (n,), q (n, 4))``."""
    from cdsp.learn.orientation import tangent_demonstrations

    e = np.mean([d.x for d in tangent_demonstrations(demos, goal)], axis=0)
    t = np.mean([d.t - d.t[0] for d in demos], axis=0)
    return t, quat.multiply(goal, quat.exp(0.5 * e))


def perturbed_starts(start: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` orientations: ``start`` turned by 0.2-0.5 rad about random axes (world frame)."""
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.2, 0.5, size=(n, 1))
    return quat.multiply(quat.from_rotation_vector(axes * angles), start)


def peak_angular_speed(q: np.ndarray, dt: float) -> float:
    """The largest angular speed along a sampled orientation path [rad/s]."""
    return float(np.max(quat.distance(q[1:], q[:-1]))) / dt


def run_task(index: int, method: str, fit_options: dict[str, Any]) -> dict[str, Any]:
    """Fit and score one method on one motion; returns the record (with figure data for the first motions)."""
    from cdsp.datasets.synthetic_orientation import synthetic_orientation_motions

    motion = synthetic_orientation_motions()[index]
    demos = list(motion.demos)
    goal = motion.goal
    t_mean, q_mean = mean_demonstration(demos, goal)
    rng = np.random.default_rng(1000 + index)
    starts = perturbed_starts(q_mean[0], N_PERTURBED, rng)
    n_mean = len(t_mean)
    dt_mean = float(t_mean[1])

    if method in ("cdsp", "cdsp-uncoupled", "cdsp-untimed"):
        from cdsp.learn.orientation import fit_orientation

        options = dict(fit_options, timing=False) if method == "cdsp-untimed" else fit_options
        tic = time.perf_counter()
        primitive = fit_orientation(demos, **options)
        fit_s = time.perf_counter() - tic
        if method == "cdsp-uncoupled" and primitive.time_law is not None:
            primitive = primitive.with_time_law(primitive.time_law.without_coupling())

        def reproduce(q0: np.ndarray, dt: float, n: int) -> np.ndarray:
            # the reference's duration, as the DMP is given it (ignored without a time law)
            return primitive.rollout(q0, dt, n_steps=n - 1, duration=(n - 1) * dt).q

        def final(q0: np.ndarray, dt: float, n: int) -> tuple[float, float]:
            # run on until converged: the certificate promises the goal, not a time
            run = primitive.rollout(q0, dt, until_converged=True, tol=CONVERGENCE_TOL / 10, max_steps=FINAL_CAP * n)
            return run.final_angle, float(run.t[-1])
    elif method == "dmp":
        from cdsp.bench.dmp import fit_dmp, run_dmp

        dmp, fit_s = fit_dmp(t_mean, np.zeros((n_mean, 3)), q_mean)

        def reproduce(q0: np.ndarray, dt: float, n: int) -> np.ndarray:
            dmp.dt_ = dt  # the test demonstration's clock
            return run_dmp(dmp, np.zeros(3), q0, np.zeros(3), goal, n)[1]

        def final(q0: np.ndarray, dt: float, n: int) -> tuple[float, float]:
            # a DMP's clock ends the motion: FINAL_HORIZON times the duration is enough
            return float(quat.distance(reproduce(q0, dt, FINAL_HORIZON * n)[-1], goal)), FINAL_HORIZON * n * dt
    else:
        raise ParameterError(f"expected a method from {METHODS}, got {method!r}")

    demo_err, demo_path, demo_final, norm_err, settle, first = [], [], [], [], [], None
    for demo in demos:
        n, dt = demo.n_samples, demo.mean_dt
        q = reproduce(demo.start_quaternion, dt, n)
        demo_err.append(float(np.mean(quat.distance(q, demo.quaternion))))
        demo_path.append(orientation_path_error(q, demo.quaternion))
        angle, seconds = final(demo.start_quaternion, dt, n)
        demo_final.append(angle)
        settle.append(seconds / demo.duration)
        norm_err.append(float(np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0))))
        if first is None:
            first = q
    pert_err, pert_path, pert_final, pert_peak = [], [], [], []
    demo_peak = peak_angular_speed(q_mean, dt_mean)
    for q0 in starts:
        q = reproduce(q0, dt_mean, n_mean)
        pert_err.append(float(np.mean(quat.distance(q, q_mean))))
        pert_path.append(orientation_path_error(q, q_mean))
        pert_peak.append(peak_angular_speed(q, dt_mean) / demo_peak)
        angle, seconds = final(q0, dt_mean, n_mean)
        pert_final.append(angle)
        settle.append(seconds / float(t_mean[-1]))
        norm_err.append(float(np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0))))
    random_converged = None
    if method != "dmp" and primitive.certified:
        q0 = quat.check_unit(rng.normal(size=(N_RANDOM, 4)), normalize=True)
        result = primitive.rollout(q0, dt_mean, until_converged=True, tol=CONVERGENCE_TOL / 10, max_steps=200_000)
        finals = quat.distance(result.q[-1], goal[None, :])
        random_converged = int(np.sum(finals < CONVERGENCE_TOL))
        norm_err.append(float(np.max(np.abs(np.linalg.norm(result.q, axis=-1) - 1.0))))
    record = {
        "motion": motion.name,
        "method": method,
        "non_monotone": motion.non_monotone,
        "fit_s": fit_s,
        "demo_err": float(np.mean(demo_err)),
        "demo_final_max": float(np.max(demo_final)),
        "perturbed_err": float(np.mean(pert_err)),
        "demo_path_err": float(np.mean(demo_path)),
        "perturbed_path_err": float(np.mean(pert_path)),
        "perturbed_final_max": float(np.max(pert_final)),
        "perturbed_peak_speed": float(np.mean(pert_peak)),
        "unit_norm_err_max": float(np.max(norm_err)),
        "settle_max": float(np.max(settle)),
        "random_converged": random_converged,
        "converged": bool(max(np.max(demo_final), np.max(pert_final)) < CONVERGENCE_TOL
                          and (random_converged in (None, N_RANDOM))),
    }  # fmt: skip
    if index < FIGURE_MOTIONS:
        record["_figure"] = {"t": demos[0].t - demos[0].t[0], "q": first, "demos": [(d.t - d.t[0], d.quaternion) for d in demos]}
    return record


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-method means/medians and the cdsp / dmp ratios (a None score, a stored NaN, counts as NaN)."""
    summary: dict[str, Any] = {}
    for method in METHODS:
        rows = [r for r in records if r["method"] == method and "error" not in r]
        if not rows:
            continue

        def values(key: str) -> np.ndarray:
            return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)

        summary[method] = {
            "n_motions": len(rows),
            "demo_err_mean": float(np.mean(values("demo_err"))),
            "perturbed_err_mean": float(np.mean(values("perturbed_err"))),
            "demo_path_err_mean": float(np.mean(values("demo_path_err"))),
            "perturbed_path_err_mean": float(np.mean(values("perturbed_path_err"))),
            "demo_final_max": float(np.max(values("demo_final_max"))),
            "perturbed_final_max": float(np.max(values("perturbed_final_max"))),
            "perturbed_peak_speed_median": float(np.median(values("perturbed_peak_speed"))),
            "unit_norm_err_max": float(np.max(values("unit_norm_err_max"))),
            "fit_s_median": float(np.median(values("fit_s"))),
            "fit_s_max": float(np.max(values("fit_s"))),
            "settle_max": float(np.max(values("settle_max"))),
            "converged": int(sum(r["converged"] for r in rows)),
        }
    for method in ("cdsp", "cdsp-uncoupled", "cdsp-untimed"):
        if method in summary and "dmp" in summary:
            c, d = summary[method], summary["dmp"]
            summary[f"ratios_{method.replace('-', '_')}_over_dmp"] = {
                "demo_err": c["demo_err_mean"] / d["demo_err_mean"],
                "perturbed_err": c["perturbed_err_mean"] / d["perturbed_err_mean"],
                "demo_path_err": c["demo_path_err_mean"] / d["demo_path_err_mean"],
                "perturbed_path_err": c["perturbed_path_err_mean"] / d["perturbed_path_err_mean"],
                "fit_s_median": c["fit_s_median"] / d["fit_s_median"],
            }
    return summary


def format_table(summary: dict[str, Any]) -> str:
    """A plain-text table of the summary, the unit of each column in its header."""
    lines = [("errors: mean angle, time-aligned (in brackets: path, after time warping); peak speed from the "
              "perturbed starts relative to the mean demonstration's (median)"),
             (f"{'method':<14}  {'demo err [rad]':<17}  {'perturbed err [rad]':<19}  {'peak speed [x]':>14}  "
              f"{'final max [rad]':>15}  {'|q|-1 max [-]':>13}  {'median fit [s]':>14}  converged")]  # fmt: skip
    for method in METHODS:
        if method in summary:
            s = summary[method]
            final = max(s["demo_final_max"], s["perturbed_final_max"])
            demo = f"{s['demo_err_mean']:.4f} ({s['demo_path_err_mean']:.4f})"
            perturbed = f"{s['perturbed_err_mean']:.4f} ({s['perturbed_path_err_mean']:.4f})"
            lines.append(
                f"{method:<14}  {demo:<17}  {perturbed:<19}  "
                f"{s['perturbed_peak_speed_median']:13.2f}x  {final:15.2e}  "
                f"{s['unit_norm_err_max']:13.1e}  {s['fit_s_median']:14.3f}  {s['converged']}/{s['n_motions']}"
            )
    for method in ("cdsp", "cdsp-uncoupled", "cdsp-untimed"):
        r = summary.get(f"ratios_{method.replace('-', '_')}_over_dmp")
        if r is not None:
            lines.append(f"{method}/dmp: demo err {r['demo_err']:.2f}x (path {r['demo_path_err']:.2f}x), "
                         f"perturbed err {r['perturbed_err']:.2f}x (path {r['perturbed_path_err']:.2f}x), "
                         f"fit time {r['fit_s_median']:.2f}x")
    return "\n".join(lines)


def run_orientation_benchmark(
    *,
    motions: Sequence[int] | None = None,
    methods: Sequence[str] = METHODS,
    out_dir: str | os.PathLike | None = None,
    jobs: int = 2,
    fit_options: dict[str, Any] | None = None,
    figures: bool = True,
    progress: bool = True,
    resume: bool = False,
    executor: Any = None,
) -> dict[str, Any]:
    """Run the benchmark; with ``out_dir`` keep each finished task in ``tasks/`` and write results.json, quaternions.png and errors.png.

    Args:
        motions: indices of the motions to run (default all 50).
        methods: from :data:`METHODS`.
        out_dir: output folder (created); None writes nothing.
        jobs: worker processes.
        fit_options: keyword arguments for :func:`cdsp.learn.orientation.fit_orientation`.
        figures: draw the figures (with ``out_dir``, once every task is finished).
        progress: progress bar on stderr.
        resume: reuse the finished tasks of a stopped run of the same configuration in
            ``out_dir`` (:class:`~cdsp.bench.journal.Journal`).
        executor: where the tasks run (:mod:`cdsp.executor`; default the pool).

    Raises:
        ParameterError: ``resume`` and ``out_dir`` holds a run of another configuration.
        BenchmarkInterrupted: SIGINT / SIGTERM; ``results.json`` then holds what finished.
    """
    from cdsp.bench.journal import Journal, run_identity, run_journaled
    from cdsp.bench.runner import stop_on_signals
    from cdsp.datasets.synthetic_orientation import N_MOTIONS

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ParameterError(f"expected methods from {METHODS}, got {unknown}")
    indices = list(range(N_MOTIONS)) if motions is None else [int(i) for i in motions]
    bad = [i for i in indices if not 0 <= i < N_MOTIONS]
    if bad:
        raise ParameterError(f"motion indices must be in 0..{N_MOTIONS - 1}, got {bad}")
    methods = list(dict.fromkeys(methods))
    options = dict(fit_options or {})
    pairs = [(i, m) for i in indices for m in methods]
    settings = {"motions": indices, "methods": methods, "fit_options": options}
    journal = Journal(out_dir, run_identity("orientation", settings), [task_id(i, m) for i, m in pairs],
                      resume=resume, outputs=FIGURES, progress=progress)  # fmt: skip

    def build(records: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "benchmark": "orientation",
            "config": {
                "motions": indices, "methods": methods, "jobs": jobs, "fit_options": options,
                "n_perturbed": N_PERTURBED, "n_random": N_RANDOM, "final_horizon_dmp": FINAL_HORIZON,
                "final_cap_cdsp": FINAL_CAP, "started": journal.started, "python": platform.python_version(),
                "machine": platform.machine(), "cpus": os.cpu_count(),
            },
            "results": records,
            "summary": summarize(records),
        }  # fmt: skip

    def stored(name: str, result: Any) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
        index, method = pairs[journal.task_ids.index(name)]
        if isinstance(result, BaseException):
            return {"motion": f"motion_{index:02d}", "method": method, "error": f"{type(result).__name__}: {result}",
                    "converged": False}, None  # fmt: skip
        record = dict(result)
        figure = record.pop("_figure", None)
        if figure is None:
            return record, None
        arrays = {"t": figure["t"], "q": figure["q"]}
        for k, (t, q) in enumerate(figure["demos"]):
            arrays.update({f"demo_t_{k}": t, f"demo_q_{k}": q})
        return record, arrays

    with stop_on_signals():
        document = run_journaled(
            journal, run_task, [(i, m, options) for i, m in pairs], build, store=stored, jobs=jobs,
            progress=progress, desc="orientation", executor=executor,
            describe=lambda r: f"{r['motion']} {r['method']}: demo err {r['demo_err']:.4f}, "
            f"perturbed {r['perturbed_err']:.4f}, fit {r['fit_s']:.2f} s",
        )  # fmt: skip
        if journal.out is not None and figures:
            write_figures(document, journal, pairs, journal.out)
    return document


#: The errors of ``errors.png``: key -> panel title (all in rad).
ERROR_PANELS = {
    "demo_err": "from the demonstrations' starts,\ntime-aligned",
    "demo_path_err": "from the demonstrations' starts,\npath (after time warping)",
    "perturbed_err": "from 20 perturbed starts,\ntime-aligned",
    "perturbed_path_err": "from 20 perturbed starts,\npath (after time warping)",
}


def write_figures(document: dict[str, Any], journal: Any, pairs: Sequence[tuple[int, str]], out: Path) -> list[Path]:
    """Draw ``quaternions.png`` and ``errors.png`` into ``out`` from the run's records and stored figure data."""
    from cdsp.bench.pose_figures import (
        plot_error_distributions,
        plot_quaternion_panels,
    )

    figure_data = {}
    for index, method in pairs:
        arrays = journal.arrays(task_id(index, method))
        if arrays is not None:
            n_demos = sum(key.startswith("demo_t_") for key in arrays)
            figure_data[(index, method)] = {
                "t": arrays["t"], "q": arrays["q"],
                "demos": [(arrays[f"demo_t_{k}"], arrays[f"demo_q_{k}"]) for k in range(n_demos)],
            }  # fmt: skip
    n_motions = len({index for index, _ in pairs})
    return [
        plot_quaternion_panels(figure_data, out / "quaternions.png"),
        plot_error_distributions(
            [r for r in document["results"] if "error" not in r], tuple(ERROR_PANELS), out / "errors.png",
            labels=ERROR_PANELS, ylabel="mean angle error",
            title=f"orientation benchmark: mean angle to the reference per motion ({n_motions} motion(s)), "
            "one box per method",
        ),
    ]  # fmt: skip


def redraw(run: Any, out: Path) -> list[Path]:
    """Draw a finished run's figures again into ``out`` from what it stored (:func:`cdsp.bench.figures.redraw_figures`)."""
    pairs = [(int(i), m) for i in run.settings["motions"] for m in run.settings["methods"]]
    return write_figures(run.document, run, pairs, out)


def task_id(index: int, method: str) -> str:
    """The name of a (motion, method) task in the run's journal, e.g. ``"motion_03.dmp"``."""
    return f"motion_{index:02d}.{method}"


def _run_cli(args: Any) -> int:
    if args.jobs < 1 or (args.motions is not None and args.motions < 1):
        raise UsageError("--jobs and --motions must be positive")
    motions = None if args.motions is None else range(min(args.motions, 50))
    document = run_orientation_benchmark(motions=motions, out_dir=args.out, jobs=args.jobs, figures=not args.no_figures,
                                         progress=not args.quiet, resume=args.resume, executor=args.executor)  # fmt: skip
    print(f"orientation benchmark, {len(document['config']['motions'])} motion(s), {document['wall_s']:.1f} s")
    print(format_table(document["summary"]))
    print(f"wrote {args.out / 'results.json'}")
    return 0
