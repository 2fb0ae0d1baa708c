"""``cdsp tune`` on the 30 LASA motions, on the built-in pool and on a local Ray, side by side in one run.

Measures (into OUT/results.json and OUT/tune_executors.png):

- wall time of the same tune (30 motions x 3 K x 3 gamma x 7 leave-one-out folds, then 30 refits)
  on each executor with the same number of workers, Ray's start-up time apart, and the per-task
  overhead: (wall x workers - the tasks' own compute seconds) / tasks;
- whether the two libraries are identical (numbers to 1e-12 relative, wall-clock times aside);
- accuracy: the mean LASA SEA of the tuned models against the default settings' (``cdsp.fit``'s
  K in 6/8/10 by training SEA, gamma 1), protocol all (tuned and scored on the 7 demonstrations;
  the tune itself only ever scores a held-out demonstration) and, with ``--holdout``, protocol
  holdout (tuned on demonstrations 1-4 by leave-one-out, scored on 5-7, which the tune never sees).

    python benchmarks/tune_executors.py --out benchmarks/results/tune_executors --holdout

The libraries are written to a temporary folder (``--work`` keeps them).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from cdsp.bench.evaluation import evaluate_primitive
from cdsp.bench.journal import without_timing
from cdsp.bench.lasa import HOLDOUT_TRAIN
from cdsp.io import write_json_atomic
from cdsp.skills import (
    Skill,
    candidate_grid,
    fit_library,
    lasa_skills,
    load_skill,
    tune_library,
)


def comparable(index: dict[str, Any]) -> dict[str, Any]:
    """The index without wall-clock times and model hashes (model files hold the fits' times)."""
    skills = {name: {k: v for k, v in without_timing(entry).items() if k != "sha256"} for name, entry in index["skills"].items()}
    return {**without_timing(index), "skills": skills}


def largest_difference(a: Any, b: Any) -> float:
    """Largest relative difference between two JSON values of the same shape (inf if the shapes differ)."""
    if isinstance(a, dict):
        if not isinstance(b, dict) or a.keys() != b.keys():
            return math.inf
        return max([largest_difference(a[k], b[k]) for k in a], default=0.0)
    if isinstance(a, list):
        if not isinstance(b, list) or len(a) != len(b):
            return math.inf
        return max([largest_difference(x, y) for x, y in zip(a, b, strict=True)], default=0.0)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if a == b:
            return 0.0
        if not (math.isfinite(a) and math.isfinite(b)):
            return math.inf
        return abs(a - b) / max(abs(a), abs(b))
    return 0.0 if a == b else math.inf


def tune_on(executor: str, skills: list[Skill], folder: Path, args: argparse.Namespace) -> dict[str, Any]:
    grid = candidate_grid(["cdsp"], args.components, args.gammas)
    startup = 0.0
    if executor == "ray":  # started here, so that its start-up is timed apart from the tune
        import ray

        from cdsp.bench.ray_tasks import LOCAL_OBJECT_STORE_BYTES
        from cdsp.bench.runner import THREAD_VARIABLES

        tic = time.perf_counter()
        ray.init(num_cpus=args.jobs, include_dashboard=False, log_to_driver=False, logging_level="warning",
                 object_store_memory=LOCAL_OBJECT_STORE_BYTES,
                 runtime_env={"env_vars": dict.fromkeys(THREAD_VARIABLES, "1")})  # fmt: skip
        ray.get([ray.remote(num_cpus=1)(lambda: 0).remote() for _ in range(args.jobs)])  # the workers are up
        startup = time.perf_counter() - tic
    try:
        tic = time.perf_counter()
        index = tune_library(skills, folder, candidates=grid, score=args.score, executor=executor, jobs=args.jobs,
                             progress=not args.quiet)  # fmt: skip
        wall = time.perf_counter() - tic
    finally:
        if executor == "ray":
            import ray

            ray.shutdown()
    folds = json.loads((folder / "tuning" / "results.json").read_text())["folds"]
    durations = [record.get("seconds", 0.0) for record in folds] + [e.get("fit_s", 0.0) for e in index["skills"].values()]
    task_s = sum(durations)
    overhead = (wall * args.jobs - task_s) / len(durations)
    return {
        "executor": executor, "workers": args.jobs, "tasks": len(durations), "wall_s": wall, "startup_s": startup,
        "task_compute_s": task_s, "task_s_median": statistics.median(durations), "task_s_max": max(durations),
        "overhead_ms_per_task": 1e3 * overhead, "projection": projection(durations, overhead, startup),
        "index": index,
    }  # fmt: skip


#: Worker counts of the projection.
PROJECTED_WORKERS = (1, 2, 4, 8, 16, 32, 64, 128)


def projection(durations: list[float], overhead_s: float, startup_s: float) -> list[dict[str, float]]:
    """Wall time of the same tasks on n workers: each task's measured compute seconds plus the measured
    per-task overhead, handed in submission order to the first free worker (as Ray and the pool do),
    plus the executor's start-up. Assumes the cluster's cores are as fast as this machine's."""
    import heapq

    rows = []
    for n in PROJECTED_WORKERS:
        free = [0.0] * n
        for seconds in durations:
            heapq.heappush(free, heapq.heappop(free) + seconds + max(overhead_s, 0.0))
        wall = startup_s + max(free)
        rows.append({"workers": n, "wall_s": wall, "speed_up": None})
    for row in rows:
        row["speed_up"] = rows[0]["wall_s"] / row["wall_s"]
    return rows


def accuracy(index: dict[str, Any], default: dict[str, Any]) -> dict[str, Any]:
    names = sorted(index["skills"])
    tuned = {n: index["skills"][n]["reproduction_error"]["sea"] for n in names}
    plain = {n: default["skills"][n]["reproduction_error"]["sea"] for n in names}
    chosen = [index["skills"][n]["tuning"]["chosen"] for n in names]
    return {
        "mean_sea_tuned": statistics.fmean(tuned.values()), "mean_sea_default": statistics.fmean(plain.values()),
        "better_on": sum(tuned[n] < plain[n] for n in names), "motions": len(names),
        "converged_tuned": sum(bool(index["skills"][n]["converged"]) for n in names),
        "per_motion": {n: {"tuned": tuned[n], "default": plain[n], "chosen": index["skills"][n]["tuning"]["chosen"],
                           "default_K": default["skills"][n]["fitted"]["n_components"]} for n in names},
        "chosen_counts": {label: chosen.count(label) for label in sorted(set(chosen))},
    }  # fmt: skip


def holdout(skills: list[Skill], work: Path, args: argparse.Namespace) -> dict[str, Any]:
    train = [Skill(s.name, s.kind, s.demos[:HOLDOUT_TRAIN], s.source) for s in skills]
    tic = time.perf_counter()
    tuned = tune_library(train, work / "holdout_tuned", candidates=candidate_grid(["cdsp"], args.components, args.gammas),
                         score=args.score, jobs=args.jobs, progress=not args.quiet)  # fmt: skip
    tune_s = time.perf_counter() - tic
    fit_library(train, work / "holdout_default", jobs=args.jobs, progress=not args.quiet)
    rows = {}
    for skill in skills:
        test = list(skill.demos[HOLDOUT_TRAIN:])
        scores = {}
        for label, folder in (("tuned", work / "holdout_tuned"), ("default", work / "holdout_default")):
            evaluation = evaluate_primitive(load_skill(folder, skill.name), test)
            scores[label] = {"sea": evaluation.sea, "dtwd": evaluation.dtwd, "converged": evaluation.converged}
        rows[skill.name] = {**scores, "chosen": tuned["skills"][skill.name]["tuning"]["chosen"]}
    return {
        "tune_wall_s": tune_s,
        "mean_sea_tuned": statistics.fmean(r["tuned"]["sea"] for r in rows.values()),
        "mean_sea_default": statistics.fmean(r["default"]["sea"] for r in rows.values()),
        "better_on": sum(r["tuned"]["sea"] < r["default"]["sea"] for r in rows.values()), "motions": len(rows),
        "converged_tuned": sum(r["tuned"]["converged"] for r in rows.values()),
        "converged_default": sum(r["default"]["converged"] for r in rows.values()),
        "per_motion": rows,
    }  # fmt: skip


def figure(document: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = document["executors"]
    per_motion = document["accuracy_all"]["per_motion"]
    names = sorted(per_motion)
    fig, (ax_time, ax_sea) = plt.subplots(1, 2, figsize=(14, 4.5), gridspec_kw={"width_ratios": [1, 4]})
    labels = [r["executor"] for r in runs]
    ax_time.bar(labels, [r["wall_s"] for r in runs], color=["tab:gray", "tab:blue"][: len(runs)], label="tune")
    ax_time.bar(labels, [r["startup_s"] for r in runs], bottom=[r["wall_s"] for r in runs], color="tab:orange",
                label="Ray start-up")  # fmt: skip
    ax_time.set_ylabel("wall time [s]")
    ax_time.set_title(f"{runs[0]['tasks']} tasks, {runs[0]['workers']} workers")
    ax_time.legend()
    x = range(len(names))
    ax_sea.bar([i - 0.2 for i in x], [per_motion[n]["default"] for n in names], 0.4, label="default settings")
    ax_sea.bar([i + 0.2 for i in x], [per_motion[n]["tuned"] for n in names], 0.4, label="tuned (leave-one-out)")
    ax_sea.set_xticks(list(x), names, rotation=70, fontsize=7)
    ax_sea.set_ylabel("SEA [mm²], protocol all")
    acc = document["accuracy_all"]
    ax_sea.set_title(f"mean SEA: default {acc['mean_sea_default']:.1f}, tuned {acc['mean_sea_tuned']:.1f}")
    ax_sea.legend()
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_tune"), help="folder for results.json and the figure")
    parser.add_argument("--shapes", default="all", help="LASA motions, comma-separated (default all)")
    parser.add_argument("--executors", default="pool,ray", help="executors to compare (default pool,ray)")
    parser.add_argument("--components", type=lambda t: [int(v) for v in t.split(",")], default=[6, 8, 10])
    parser.add_argument("--gammas", type=lambda t: [float(v) for v in t.split(",")], default=[0.5, 1.0, 2.0])
    parser.add_argument("--score", default="sea", help="held-out score of the tune (default sea: the LASA metric)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--holdout", action="store_true", help="also tune on demonstrations 1-4 and score on 5-7")
    parser.add_argument("--work", type=Path, default=None, help="keep the libraries here (default: a temporary folder)")
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    skills = lasa_skills(args.shapes)
    work = args.work or Path(tempfile.mkdtemp(prefix="tune_executors_"))
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    load_before = os.getloadavg()
    try:
        runs = [tune_on(e, skills, work / f"tuned_{e}", args) for e in args.executors.split(",")]
        tic = time.perf_counter()
        default = fit_library(skills, work / "default", jobs=args.jobs, progress=not args.quiet)
        default_s = time.perf_counter() - tic
        document: dict[str, Any] = {
            "benchmark": "tune_executors", "started_utc": started, "machine": platform.machine(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "load_average_before": load_before,
            "grid": {"methods": ["cdsp"], "components": args.components, "gammas": args.gammas, "score": args.score},
            "executors": [{k: v for k, v in r.items() if k != "index"} for r in runs],
            "identical": None, "largest_relative_difference": None,
            "default_fit_wall_s": default_s,
            "accuracy_all": accuracy(runs[0]["index"], default),
        }  # fmt: skip
        if len(runs) > 1:
            difference = largest_difference(comparable(runs[0]["index"]), comparable(runs[1]["index"]))
            document["largest_relative_difference"] = difference
            document["identical"] = difference <= 1e-12
            document["ray_over_pool_wall"] = runs[1]["wall_s"] / runs[0]["wall_s"]
        if args.holdout:
            document["accuracy_holdout"] = holdout(skills, work, args)
        document["load_average_after"] = os.getloadavg()
        args.out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(document, args.out / "results.json")
        figure(document, args.out / "tune_executors.png")
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    acc = document["accuracy_all"]
    for run in document["executors"]:
        print(f"{run['executor']}: {run['tasks']} tasks in {run['wall_s']:.1f} s (+ start-up {run['startup_s']:.1f} s), "
              f"overhead {run['overhead_ms_per_task']:.1f} ms per task; projected wall time: "
              + ", ".join(f"{p['workers']} workers {p['wall_s']:.0f} s" for p in run["projection"]))  # fmt: skip
    print(f"identical: {document['identical']} (largest relative difference {document['largest_relative_difference']})")
    print(f"protocol all: mean SEA default {acc['mean_sea_default']:.1f}, tuned {acc['mean_sea_tuned']:.1f} "
          f"(better on {acc['better_on']}/{acc['motions']})")  # fmt: skip
    if "accuracy_holdout" in document:
        h = document["accuracy_holdout"]
        print(f"protocol holdout: mean SEA default {h['mean_sea_default']:.1f}, tuned {h['mean_sea_tuned']:.1f} "
              f"(better on {h['better_on']}/{h['motions']}; converged {h['converged_tuned']} / {h['converged_default']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
