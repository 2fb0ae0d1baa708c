"""How much of the robottasks holdout orientation error any mean-timed reproduction must keep.

The holdout protocol (``cdsp bench robottasks``) trains on demonstrations 0-5 of a task and
scores time-aligned reproductions of 6-8. A primitive that follows the training
demonstrations' mean timing can at best reproduce a test demonstration's *own path* on that
timing. This script measures that: each test demonstration's path, re-timed so that its
progress (the fraction of its turned arc length) follows the mean progress of the training
demonstrations, scored against the demonstration itself (the benchmark's time-aligned
orientation error). It also scores, per test demonstration, the nearest training
demonstration (each expressed relative to its own final orientation, replayed on the test
demonstration's goal) and the time-aligned mean of the training demonstrations in the tangent
chart, blended as the time law's coupling blends them (inverse squared distance of the
starts).

Training demonstrations only decide the timing: nothing here is fitted on the test ones.

    python benchmarks/robottasks_timing_bound.py --data ../shared/data/robottasks --out benchmarks/results/robottasks_timing_bound.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cdsp.io import write_json_atomic
from cdsp.spaces import quaternion as quat

HOLDOUT_TRAIN = 6  # as cdsp.bench.robottasks


def progress(q: np.ndarray) -> np.ndarray:
    """The fraction of the turned arc length at each sample of a quaternion path (n, 4): 0 to 1."""
    q = quat.make_continuous(np.asarray(q, dtype=np.float64))
    arc = np.concatenate([[0.0], np.cumsum(quat.distance(q[1:], q[:-1]))])
    return arc / arc[-1] if arc[-1] > 0 else np.linspace(0.0, 1.0, len(q))


def retimed(q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The path ``q`` (n, 4) re-timed so that its progress at sample i is ``target[i]`` (normalised lerp between samples)."""
    q = quat.make_continuous(np.asarray(q, dtype=np.float64))
    own = np.maximum.accumulate(progress(q))
    at = np.interp(target, own, np.arange(len(q)))
    k = np.clip(np.floor(at).astype(int), 0, len(q) - 2)
    a = (at - k)[:, None]
    out = (1.0 - a) * q[k] + a * q[k + 1]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def timing_bound(test_q: np.ndarray, train_q: list[np.ndarray]) -> float:
    """Mean angle between ``test_q`` and its own path on the training paths' mean progress (same sample count)."""
    mean_progress = np.mean([progress(q) for q in train_q], axis=0)
    return float(np.mean(quat.distance(retimed(test_q, mean_progress), test_q)))


def tangent(q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """``e = 2 log(conj(goal) q)`` along a path, shape (n, 3)."""
    return quat.to_rotation_vector(quat.make_continuous(quat.multiply(quat.conjugate(goal)[None], q)))


def task_record(demos: np.ndarray) -> dict:
    """Per test demonstration of one task (array (9, n, 7)): the bound, the nearest training demonstration, the blend."""
    quats = [quat.make_continuous(d[:, 3:] / np.linalg.norm(d[:, 3:], axis=1, keepdims=True)) for d in demos]
    goals = [q[-1] for q in quats]
    train = range(HOLDOUT_TRAIN)
    e_train = np.stack([tangent(quats[i], goals[i]) for i in train])
    rows = []
    for j in range(HOLDOUT_TRAIN, len(demos)):
        ref = quats[j]

        def replay(e: np.ndarray, j=j, ref=ref) -> float:
            return float(np.mean(quat.distance(quat.multiply(goals[j][None], quat.exp(0.5 * e)), ref)))

        start = tangent(ref[:1], goals[j])[0]
        weights = 1.0 / np.maximum(np.sum((e_train[:, 0] - start) ** 2, axis=1), 1e-24)
        weights /= weights.sum()
        nearest = [replay(e_train[i]) for i in train]
        rows.append({
            "demonstration": j,
            "own_path_on_mean_timing": timing_bound(ref, [quats[i] for i in train]),
            "nearest_training_demonstration": float(min(nearest)),
            "training_demonstrations": nearest,
            "blend_of_training_demonstrations": replay(np.einsum("i,itk->tk", weights, e_train)),
            "mean_of_training_demonstrations": replay(e_train.mean(axis=0)),
        })  # fmt: skip
    keys = [k for k in rows[0] if k not in ("demonstration", "training_demonstrations")]
    return {"test": rows, "mean": {k: float(np.mean([r[k] for r in rows])) for k in keys}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data/robottasks"))
    parser.add_argument("--out", type=Path, default=Path("robottasks_timing_bound.json"))
    args = parser.parse_args()
    records = {}
    for path in sorted(args.data.glob("*.npy")):
        demos = np.load(path)
        if len(demos) <= HOLDOUT_TRAIN:
            continue
        records[path.stem] = task_record(demos)
        m = records[path.stem]["mean"]
        print(f"{path.stem}: own path on the training mean timing {m['own_path_on_mean_timing']:.3f} rad, "
              f"nearest training demonstration {m['nearest_training_demonstration']:.3f}, "
              f"blend {m['blend_of_training_demonstrations']:.3f}, mean {m['mean_of_training_demonstrations']:.3f}")  # fmt: skip
    write_json_atomic({"benchmark": "robottasks_timing_bound", "protocol": "holdout", "tasks": records}, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
