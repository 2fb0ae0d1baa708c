"""Pose primitives on the real recorded poses of robottasks, side by side with the Cartesian DMP.

Protocols (``docs/benchmarks.md#recorded-poses-robottasks``): ``all`` trains on the 9 demonstrations and reproduces each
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

The tasks are the recordings in the data folder: the public set's three (openbox, pouring,
bottle2shelf) and any other ``<task>.npy`` of the same format
(:func:`cdsp.datasets.robottasks.find_robottasks`); the SE(3) LPV-DS anchors exist for the
three public tasks only, the others have none.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.bench.commands import ROBOTTASKS_PROTOCOLS as PROTOCOLS
from cdsp.exceptions import DemonstrationError, ParameterError, UsageError
from cdsp.spaces import quaternion as quat

METHODS = ("cdsp", "cdsp-traj", "dmp")
#: The methods fitted as pose primitives (:func:`cdsp.fit_pose`); the DMP is the Cartesian baseline.
POSE_METHODS = tuple(m for m in METHODS if m != "dmp")
HOLDOUT_TRAIN = 6
HORIZON = 5  # final errors after this many times the duration
POSITION_TOL = 0.1  # [cm]
ANGLE_TOL = 1e-3  # [rad]
#: Figures the benchmark writes in its output folder.
FIGURES = ("errors.png",)

#: Peers' scores measured on this kind of machine (docs/benchmarks.md#robottasks), not re-run here:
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
    if method in POSE_METHODS:
        from cdsp.learn.pose import fit_pose

        tic = time.perf_counter()
        primitive = fit_pose(train, **{"align_goals": True, **fit_options, "method": method})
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
        ("| task | method | protocol | pos SEA [cm^2] | pos DTWD [cm] | ori err [rad] | ori path err [rad] "
         "| pos final max [cm] | ori final max [rad] | fit [s] |"),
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
            lines.append(f"| {r['task']} | SE(3) LPV-DS (anchor) | {r['protocol']} | {anchor[0]} | {anchor[1]} | {anchor[2]} | | | {anchor[3]} (ori final) | {anchor[4]} |")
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
    executor: Any = None,
) -> dict[str, Any]:
    """Run the benchmark; with ``out_dir`` keep each finished task in ``tasks/`` and write ``results.json`` and ``errors.png``.

    ``resume`` reuses the finished tasks of a stopped run of the same configuration (the same
    data files by content, wherever they are) in ``out_dir`` (:class:`~cdsp.bench.journal.Journal`);
    ``executor`` says where the tasks run (:mod:`cdsp.executor`; default the pool).

    Raises:
        DemonstrationError: a missing or malformed data file (before any work).
        ParameterError: ``resume`` and ``out_dir`` holds a run of another configuration.
        BenchmarkInterrupted: SIGINT / SIGTERM; ``results.json`` then holds what finished.
    """
    from cdsp.bench.journal import Journal, file_digest, run_identity, run_journaled
    from cdsp.bench.runner import stop_on_signals
    from cdsp.datasets.robottasks import find_robottasks, load_robottasks

    tasks = list(dict.fromkeys(find_robottasks(folder) if tasks is None else tasks))
    if not tasks:
        raise ParameterError("expected at least one task, got none")
    for name, given, known in (("method", methods, METHODS), ("protocol", protocols, PROTOCOLS)):
        unknown = [g for g in given if g not in known]
        if unknown:
            raise ParameterError(f"expected {name}s from {known}, got {unknown}")
    for task in tasks:  # a missing or malformed file fails before any work
        n_demos = len(load_robottasks(folder, task))
        if "holdout" in protocols and n_demos <= HOLDOUT_TRAIN:
            raise DemonstrationError(f"{Path(folder) / f'{task}.npy'}: protocol holdout trains on {HOLDOUT_TRAIN} "
                                     f"demonstrations and tests on the others, but the file holds {n_demos}; "
                                     "run protocol all only (protocols=('all',))")  # fmt: skip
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
            jobs=jobs, progress=progress, desc="robottasks", executor=executor,
            describe=lambda r: f"{r['task']} {r['protocol']} {r['method']}: SEA {r['sea']:.1f}, ori {r['ori_err']:.3f}, "
            f"fit {r['fit_s']:.2f} s",
        )  # fmt: skip
        if journal.out is not None:
            write_figures(document, journal.out)
    return document


def write_figures(document: dict[str, Any], out: Path) -> list[Path]:
    """Draw ``errors.png`` into ``out``: position SEA [cm²] and orientation error [rad] per task, one row per protocol."""
    from cdsp.bench.pose_figures import plot_protocol_bars

    protocols = {"all": "protocol all (DMP fitted on each test demo)",
                 "holdout": "protocol holdout (unseen test demos)"}  # fmt: skip
    done = [r for r in document["results"] if "error" not in r]
    if not done:
        return []  # every fit failed: results.json says why, there is nothing to draw
    present = list(dict.fromkeys(r["protocol"] for r in done))
    return [plot_protocol_bars(
        done, (("sea", "position SEA", "cm²"), ("ori_err", "orientation error", "rad")),
        out / "errors.png", protocols={p: protocols.get(p, f"protocol {p}") for p in present},
        title="robottasks: mean over each task's test demonstrations, per protocol (lower is better)",
    )]  # fmt: skip


def redraw(run: Any, out: Path) -> list[Path]:
    """Draw a finished run's figures again into ``out`` from its results (:func:`cdsp.bench.figures.redraw_figures`)."""
    return write_figures(run.document, out)


def _run_cli(args: Any) -> int:
    if args.jobs < 1:
        raise UsageError("--jobs must be positive")
    document = run_robottasks_benchmark(args.data, tasks=args.tasks,
                                        protocols=PROTOCOLS if args.protocols is None else args.protocols, out_dir=args.out,
                                        jobs=args.jobs, progress=not args.quiet, resume=args.resume,
                                        executor=args.executor)  # fmt: skip
    print(f"robottasks benchmark, {document['wall_s']:.1f} s")
    print(format_table(document["results"]))
    print(f"wrote {args.out / 'results.json'}")
    return 0
