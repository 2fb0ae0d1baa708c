"""How much of cdsp's time-aligned orientation error is timing: re-time the learned orbits.

For each motion of the synthetic orientation benchmark, cdsp's primitive is fitted without a
time law (the field at its own speed) and rolled out (long, fine steps) from each
demonstration's start and from the
benchmark's 20 perturbed starts. A positive speed factor on the field only re-times its
orbits, so the best any such factor could do is the monotone re-timing of the rollout that
minimises the time-aligned error against the reference (dynamic programming over the
rollout's samples, start matched). That best re-timed error is written next to the plain
time-aligned error.

    python benchmarks/orientation_retiming.py --motions 10 --out benchmarks/results/orientation_retiming.json
"""

from __future__ import annotations

import argparse
import os
import warnings
from pathlib import Path

import numpy as np

from cdsp.bench.orientation import N_PERTURBED, mean_demonstration, perturbed_starts
from cdsp.datasets.synthetic_orientation import synthetic_orientation_motions
from cdsp.io import write_json_atomic
from cdsp.learn.orientation import fit_orientation
from cdsp.learn.time_law import monotone_alignment
from cdsp.spaces import quaternion as quat

FINE = 4  # rollout steps per reference sample
LENGTH = 30  # rollout length in multiples of the reference's samples


def best_retimed_error(path_q: np.ndarray, ref_q: np.ndarray) -> float:
    """min over non-decreasing j(i), j(0) = 0, of mean_i d(path[j(i)], ref[i])."""
    cost = quat.distance(path_q[None, :, :], ref_q[:, None, :])
    matched = monotone_alignment(cost)
    return float(np.mean(cost[np.arange(len(cost)), matched]))


def motion_record(index: int) -> dict:
    motion = synthetic_orientation_motions()[index]
    demos = list(motion.demos)
    t_mean, q_mean = mean_demonstration(demos, motion.goal)
    starts = perturbed_starts(q_mean[0], N_PERTURBED, np.random.default_rng(1000 + index))
    primitive = fit_orientation(demos, timing=False)  # the field at its own speed: what a speed factor would re-time

    def scores(q0: np.ndarray, ref: np.ndarray, dt: float) -> tuple[float, float]:
        plain = primitive.rollout(q0, dt, n_steps=len(ref) - 1).q
        long = primitive.rollout(q0, dt / FINE, n_steps=LENGTH * FINE * len(ref)).q[::FINE // 2]
        return float(np.mean(quat.distance(plain, ref))), best_retimed_error(long, ref)

    demo = [scores(d.start_quaternion, d.quaternion, d.mean_dt) for d in demos]
    perturbed = [scores(q0, q_mean, float(t_mean[1])) for q0 in starts]
    return {
        "motion": motion.name,
        "non_monotone": motion.non_monotone,
        "demo_err": float(np.mean([s[0] for s in demo])),
        "demo_err_best_retimed": float(np.mean([s[1] for s in demo])),
        "perturbed_err": float(np.mean([s[0] for s in perturbed])),
        "perturbed_err_best_retimed": float(np.mean([s[1] for s in perturbed])),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--motions", type=int, default=10, help="the first N motions (default 10)")
    parser.add_argument("--out", type=Path, default=Path("orientation_retiming.json"))
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    warnings.simplefilter("ignore")
    records = []
    for index in range(args.motions):
        records.append(motion_record(index))
        r = records[-1]
        print(f"{r['motion']}: demo {r['demo_err']:.3f} -> {r['demo_err_best_retimed']:.3f}, "
              f"perturbed {r['perturbed_err']:.3f} -> {r['perturbed_err_best_retimed']:.3f}", flush=True)
    keys = ("demo_err", "demo_err_best_retimed", "perturbed_err", "perturbed_err_best_retimed")
    summary = {key: float(np.mean([r[key] for r in records])) for key in keys}
    print("mean " + ", ".join(f"{k} {v:.3f}" for k, v in summary.items()))
    write_json_atomic({"benchmark": "orientation_retiming", "results": records, "summary": summary}, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
