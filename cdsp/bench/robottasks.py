"""Pose primitives on the real recorded poses of robottasks, side by side with the Cartesian DMP.

Protocols (``shared/ANCHORS.md``): ``all`` trains on the 9 demonstrations and reproduces each
from its start; ``holdout`` trains on demonstrations 0-5 and reproduces 6-8 from their starts.
The demonstrations of a task end at one position but at orientations up to 0.4 rad apart, so
cdsp learns each demonstration's orientation relative to its own final orientation
(``align_goals``), and every reproduction is given its test demonstration's final pose as the
goal (:meth:`~cdsp.primitives.pose.PosePrimitive.with_goal`), as a robot is given its goal.
The DMP imitates one trajectory: under ``all`` each demonstration is imitated from its own
start, under ``holdout`` it is fitted on demonstration 0 and started from 6-8.

Metrics per reproduction, on the 1000-sample clock: position SEA (3-D, triangles) [cm^2],
position DTWD (every 10th sample) [cm], orientation error (mean over samples of
``2 arccos |<q1, q2>|``) [rad]; after five times the duration, the final distance to the goal
position [cm] and angle to the goal orientation [rad]; fit time [s].
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.bench.options import add_resume_option
from cdsp.exceptions import ParameterError, UsageError
from cdsp.spaces import quaternion as quat

METHODS = ("cdsp", "dmp")
PROTOCOLS = ("all", "holdout")
HOLDOUT_TRAIN = 6
HORIZON = 5  # final errors after this many times the duration
POSITION_TOL = 0.1  # [cm]
ANGLE_TOL = 1e-3  # [rad]
#: Figures the benchmark writes in its output folder.
FIGURES = ("errors.png",)

#: Peers' scores measured on this kind of machine (shared/ANCHORS.md), not re-run here:
#: (task, protocol) -> (pos SEA, pos DTWD, ori err, ori final, fit s) of SE(3) LPV-DS.
LPVDS_ANCHORS = {
    ("openbox", "all"): (65.3, 91.6, 0.143, 0.123, 12.10),
    ("openbox", "holdout"): (71.0, 94.8, 0.216, 0.162, 4.53),
    ("pouring", "all"): (123.8, 165.5, 0.127, 0.076, 12.48),
    ("pouring", "holdout"): (144.9, 198.4, 0.092, 0.098, 9.46),
    ("bottle2shelf", "all"): (131.1, 196.5, 0.112, 0.066, 12.32),
    ("bottle2shelf", "holdout"): (165.3, 206.1, 0.100, 0.037, 7.96),
}


def _score(demo: Any, position: np.ndarray, quaternion: np.ndarray, long_position: np.ndarray, long_quaternion: np.ndarray) -> dict[str, float]:
    from cdsp.metrics import dtw_distance, orientation_path_error, swept_error_area

    n = demo.n_samples
    return {
        "sea": swept_error_area(demo.position, position[:n]),
        "dtwd": dtw_distance(demo.position, position[:n]),
        "ori_err": float(np.mean(quat.distance(quaternion[:n], demo.quaternion))),
        "ori_path_err": orientation_path_error(quaternion[:n], demo.quaternion),
        "pos_final": float(np.linalg.norm(long_position[-1] - demo.goal_position)),
        "ori_final": float(quat.distance(long_quaternion[-1], demo.goal_quaternion)),
    }


def run_task(folder: str, task: str, protocol: str, method: str, fit_options: dict[str, Any]) -> dict[str, Any]:
    """Fit and score one method on one task under one protocol; returns the record."""
    from cdsp.datasets.robottasks import load_robottasks

    demos = load_robottasks(folder, task)
    train, test = (demos, demos) if protocol == "all" else (demos[:HOLDOUT_TRAIN], demos[HOLDOUT_TRAIN:])
    scores, fit_s = [], 0.0
    if method == "cdsp":
        from cdsp.learn.pose import fit_pose

        tic = time.perf_counter()
        primitive = fit_pose(train, **{"align_goals": True, **fit_options})
        fit_s = time.perf_counter() - tic
        for demo in test:
            moved = primitive.with_goal(demo.goal_position, demo.goal_quaternion)
            n = demo.n_samples
            # the test demonstration's duration, as the DMP is given it (for the time laws)
            run = moved.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt, n_steps=HORIZON * n - 1,
                                duration=demo.duration)  # fmt: skip
            scores.append(_score(demo, run.position, run.quaternion, run.position, run.quaternion))
    elif method == "dmp":
        from cdsp.bench.dmp import fit_dmp, run_dmp

        fitted = None
        for demo in test:
            if protocol == "all" or fitted is None:
                source = demo if protocol == "all" else train[0]
                fitted, seconds = fit_dmp(source.t, source.position, source.quaternion)
                fit_s = max(fit_s, seconds)
            n = demo.n_samples
            position, quaternion = run_dmp(fitted, demo.start_position, demo.start_quaternion,
                                           demo.goal_position, demo.goal_quaternion, HORIZON * n)  # fmt: skip
            scores.append(_score(demo, position, quaternion, position, quaternion))
    else:
        raise ParameterError(f"expected a method from {METHODS}, got {method!r}")
    record: dict[str, Any] = {"task": task, "protocol": protocol, "method": method, "fit_s": fit_s}
    for key in ("sea", "dtwd", "ori_err", "ori_path_err"):
        record[key] = float(np.mean([s[key] for s in scores]))
    record["pos_final_max"] = float(max(s["pos_final"] for s in scores))
    record["ori_final_max"] = float(max(s["ori_final"] for s in scores))
    record["converged"] = bool(record["pos_final_max"] < POSITION_TOL and record["ori_final_max"] < ANGLE_TOL)
    record["n_test"] = len(test)
    return record


def format_table(records: Sequence[dict[str, Any]]) -> str:
    """Markdown table of the records, with the SE(3) LPV-DS anchors beside them."""
    lines = [
        "| task | method | protocol | pos SEA | pos DTWD | ori err | ori path err | pos final max | ori final max | fit s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in records:
        if "error" in r:
            lines.append(f"| {r['task']} | {r['method']} | {r['protocol']} | failed: {r['error']} | | | | | | |")
            continue
        lines.append(
            f"| {r['task']} | {r['method']} | {r['protocol']} | {r['sea']:.1f} | {r['dtwd']:.1f} | {r['ori_err']:.3f} | "
            f"{r['ori_path_err']:.3f} | {r['pos_final_max']:.1e} | {r['ori_final_max']:.1e} | {r['fit_s']:.2f} |"
        )
        anchor = LPVDS_ANCHORS.get((r["task"], r["protocol"]))
        if r["method"] == "cdsp" and anchor:
            lines.append(f"| {r['task']} | SE(3) LPV-DS (ANCHORS.md) | {r['protocol']} | {anchor[0]} | {anchor[1]} | {anchor[2]} | | | {anchor[3]} (ori final) | {anchor[4]} |")
    return "\n".join(lines)


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per method and protocol: means over tasks, median fit time, convergence count (None counts as NaN)."""
    summary: dict[str, Any] = {}
    for method in METHODS:
        for protocol in PROTOCOLS:
            rows = [r for r in records if r["method"] == method and r["protocol"] == protocol and "error" not in r]

            def values(key: str) -> np.ndarray:
                return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)

            if rows:
                summary[f"{method}/{protocol}"] = {
                    "sea_mean": float(np.mean(values("sea"))),
                    "dtwd_mean": float(np.mean(values("dtwd"))),
                    "ori_err_mean": float(np.mean(values("ori_err"))),
                    "ori_path_err_mean": float(np.mean(values("ori_path_err"))),
                    "fit_s_median": float(np.median(values("fit_s"))),
                    "converged": int(sum(r["converged"] for r in rows)),
                    "n_tasks": len(rows),
                }
    return summary


def run_robottasks_benchmark(
    folder: str | os.PathLike,
    *,
    tasks: Sequence[str] | None = None,
    methods: Sequence[str] = METHODS,
    protocols: Sequence[str] = PROTOCOLS,
    out_dir: str | os.PathLike | None = None,
    jobs: int = 2,
    fit_options: dict[str, Any] | None = None,
    progress: bool = True,
    resume: bool = False,
) -> dict[str, Any]:
    """Run the benchmark; with ``out_dir`` keep each finished task in ``tasks/`` and write ``results.json`` and ``errors.png``.

    ``resume`` reuses the finished tasks of a stopped run of the same configuration (the same
    data files by content, wherever they are) in ``out_dir`` (:class:`~cdsp.bench.journal.Journal`).

    Raises:
        DemonstrationError: a missing or malformed data file (before any work).
        ParameterError: ``resume`` and ``out_dir`` holds a run of another configuration.
        BenchmarkInterrupted: SIGINT / SIGTERM; ``results.json`` then holds what finished.
    """
    from cdsp.bench.journal import Journal, file_digest, run_identity, run_journaled
    from cdsp.bench.runner import stop_on_signals
    from cdsp.datasets.robottasks import ROBOTTASKS, load_robottasks

    tasks = list(dict.fromkeys(ROBOTTASKS if tasks is None else tasks))
    for task in tasks:
        load_robottasks(folder, task)  # a missing or malformed file fails before any work
    for name, given, known in (("method", methods, METHODS), ("protocol", protocols, PROTOCOLS)):
        unknown = [g for g in given if g not in known]
        if unknown:
            raise ParameterError(f"expected {name}s from {known}, got {unknown}")
    methods, protocols = list(dict.fromkeys(methods)), list(dict.fromkeys(protocols))
    options = dict(fit_options or {})
    triples = [(t, p, m) for t in tasks for p in protocols for m in methods]
    settings = {"tasks": tasks, "methods": methods, "protocols": protocols, "fit_options": options,
                "data": {t: file_digest(Path(folder) / f"{t}.npy") for t in tasks}}  # fmt: skip
    journal = Journal(out_dir, run_identity("robottasks", settings), [".".join(triple) for triple in triples],
                      resume=resume, outputs=FIGURES, progress=progress)  # fmt: skip

    def build(records: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "benchmark": "robottasks",
            "config": {"folder": str(folder), "tasks": tasks, "methods": methods, "protocols": protocols,
                       "jobs": jobs, "fit_options": options, "clock_s": 10.0, "started": journal.started,
                       "python": platform.python_version(), "cpus": os.cpu_count()},
            "results": records,
            "summary": summarize(records),
            "anchors_lpvds": {f"{t}/{p}": v for (t, p), v in LPVDS_ANCHORS.items()},
        }  # fmt: skip

    def stored(name: str, result: Any) -> tuple[dict[str, Any], None]:
        if isinstance(result, BaseException):
            task, protocol, method = triples[journal.task_ids.index(name)]
            result = {"task": task, "protocol": protocol, "method": method, "error": f"{type(result).__name__}: {result}",
                      "converged": False}  # fmt: skip
        return result, None

    with stop_on_signals():
        document = run_journaled(
            journal, run_task, [(str(folder), t, p, m, options) for t, p, m in triples], build, store=stored,
            jobs=jobs, progress=progress, desc="robottasks",
            describe=lambda r: f"{r['task']} {r['protocol']} {r['method']}: SEA {r['sea']:.1f}, ori {r['ori_err']:.3f}, "
            f"fit {r['fit_s']:.2f} s",
        )  # fmt: skip
        if journal.out is not None:
            from cdsp.bench.pose_figures import plot_error_distributions

            plot_error_distributions([r for r in document["results"] if "error" not in r], ("sea", "ori_err"),
                                     journal.out / "errors.png", unit="cm^2 | rad")  # fmt: skip
    return document


def register(suites: Any) -> None:
    """Add ``cdsp bench robottasks`` to the bench suites."""
    parser = suites.add_parser(
        "robottasks", help="pose primitives on the recorded robottasks poses, against the Cartesian DMP",
        description="Learn pose primitives from the recorded poses in DATA (openbox.npy, pouring.npy, "
        "bottle2shelf.npy), protocols all and holdout, side by side with the Cartesian DMP; write "
        "DIR/results.json and DIR/errors.png.",
    )  # fmt: skip
    parser.add_argument("--data", type=Path, required=True, metavar="DIR", help="folder holding the robottasks .npy files")
    parser.add_argument("--out", type=Path, default=Path("bench_robottasks"), metavar="DIR", help="output folder")
    parser.add_argument("--tasks", default=None, metavar="T1,T2", help="comma-separated tasks (default: all three)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N", help="worker processes (default 2)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    add_resume_option(parser)
    parser.set_defaults(handler=_run_cli)


def _run_cli(args: Any) -> int:
    if args.jobs < 1:
        raise UsageError("--jobs must be positive")
    tasks = None if args.tasks is None else [t.strip() for t in args.tasks.split(",") if t.strip()]
    document = run_robottasks_benchmark(args.data, tasks=tasks, out_dir=args.out, jobs=args.jobs, progress=not args.quiet,
                                        resume=args.resume)  # fmt: skip
    print(f"robottasks benchmark, {document['wall_s']:.1f} s")
    print(format_table(document["results"]))
    print(f"wrote {args.out / 'results.json'}")
    return 0
