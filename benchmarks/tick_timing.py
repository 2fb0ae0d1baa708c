"""Control-tick timing on Baxter: primitive evaluation + kinematics + IK step, median per tick.

The target is a median under 0.5 ms, so that 1 kHz control is possible. Two fields are
timed, each during a real closed-loop playback (the ticks' wall times that
``robots.playback.play`` records) and part by part in tight loops:

- ``draw``: the draw demo's field (a 2-D LASA primitive on a plane + a held orientation);
- ``pose``: a pose primitive (``cdsp.learn.pose.fit_pose``) learned from the shipped
  pick_and_place recordings.

    python benchmarks/tick_timing.py --out benchmarks/results/tick_timing.json

Writes a JSON file with the medians (and 90th percentiles) in microseconds and prints a
table. Wall times depend on the machine and its load: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import qpsolvers

import cdsp
from cdsp.datasets.lasa import load_lasa
from cdsp.io import write_json_atomic
from cdsp.learn.pose import fit_pose
from robots.baxter import BaxterArm
from robots.demos.draw import TABLE_AXES, TABLE_CENTER, pen_quaternion
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.fields import HeldOrientation, PlanarField
from robots.ik import DifferentialIK
from robots.playback import play, reach

TARGET_US = 500.0


def _loop_us(function: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median and 90th percentile of ``function``'s wall time [us] over ``repeats`` calls."""
    for _ in range(min(100, repeats)):
        function()
    times = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        function()
        times[i] = time.perf_counter() - start
    return float(np.median(times) * 1e6), float(np.percentile(times, 90) * 1e6)


def _fields(arm: BaxterArm) -> dict[str, tuple[object, np.ndarray, np.ndarray]]:
    """name -> (field, start position, start quaternion)."""
    demos = load_lasa("Sshape")
    primitive = cdsp.fit(demos)
    points = np.concatenate([d.x for d in demos])
    low, high = points.min(axis=0), points.max(axis=0)
    scale = 0.2 / float(np.max(high - low))
    axes = np.array(TABLE_AXES)
    plane = PlanarField(primitive, np.array(TABLE_CENTER) - scale * axes @ ((low + high) / 2.0), axes, scale=scale)
    draw = HeldOrientation(plane, pen_quaternion(arm))
    pose_demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
    pose = fit_pose(pose_demos)
    return {
        "draw": (draw, plane.to_world(demos[0].start), draw.goal_quaternion),
        "pose": (pose, pose_demos[0].start_position, pose_demos[0].start_quaternion),
    }


def tick_record(arm: BaxterArm, ik: DifferentialIK, field: object, start_q: np.ndarray, repeats: int,
                extra_parts: Callable[..., dict[str, tuple[float, float]]] | None = None) -> tuple[object, dict]:  # fmt: skip
    """One field's tick: a 10 s closed-loop playback from ``start_q`` (its ticks' wall times), then each part
    of a tick from mid-motion timed in a tight loop (:func:`_loop_us`).

    ``extra_parts(q, jacobian, twist, problem)`` may time more parts. Returns the playback's report and
    the record (``benchmarks/export_timing.py`` times its compiled fields with it too).
    """
    report = play(arm, field, start_q, stop_when_converged=False, duration=10.0)
    ticks = report.tick_seconds * 1e6
    q = report.q[len(report.q) // 4]  # a configuration from mid-motion
    p, o, jacobian = arm.pose_and_jacobian(q)
    v, w = field.twist(p, o)
    twist = np.concatenate([v, w])
    problem = ik.build(q, jacobian, twist)

    def whole_tick() -> object:
        pp, oo, jj = arm.pose_and_jacobian(q)
        vv, ww = field.twist(pp, oo)
        return ik.step(q, np.concatenate([vv, ww]), jj)

    parts = {
        "kinematics (FK + Jacobian)": _loop_us(lambda: arm.pose_and_jacobian(q), repeats),
        "field twist": _loop_us(lambda: field.twist(p, o), repeats),
        "IK build": _loop_us(lambda: ik.build(q, jacobian, twist), repeats),
        "IK solve": _loop_us(lambda: ik.solve(problem), repeats),
        **(extra_parts(q, jacobian, twist, problem) if extra_parts is not None else {}),
        "whole tick (loop)": _loop_us(whole_tick, repeats),
    }
    return report, {
        "playback_ticks": int(ticks.size),
        "playback_tick_median_us": float(np.median(ticks)),
        "playback_tick_p90_us": float(np.percentile(ticks, 90)),
        "parts_median_p90_us": {k: {"median": m, "p90": p90} for k, (m, p90) in parts.items()},
    }


def measure(repeats: int) -> dict:
    """All timings, as a JSON-able dict."""
    arm = BaxterArm("right")
    ik = DifferentialIK(arm, dt=0.01)

    def daqp(q, jacobian, twist, problem) -> dict[str, tuple[float, float]]:
        solve = lambda: qpsolvers.solve_qp(problem.P, problem.c, lb=problem.lower, ub=problem.upper, solver="daqp")  # noqa: E731
        return {"DAQP on the same problem": _loop_us(solve, repeats)}

    results = {}
    for name, (field, position, quaternion) in _fields(arm).items():
        _, results[name] = tick_record(arm, ik, field, reach(arm, position, quaternion).q[-1], repeats, daqp)
    return {
        "target_median_us": TARGET_US,
        "control_rate_hz": 100.0,
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "fields": results,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print a table, write the JSON file."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="benchmarks/results/tick_timing.json", help="JSON file to write")
    parser.add_argument("--repeats", type=int, default=3000, help="calls per timed part")
    args = parser.parse_args(argv)
    data = measure(args.repeats)
    for name, result in data["fields"].items():
        print(f"{name}: playback tick median {result['playback_tick_median_us']:.0f} us "
              f"(p90 {result['playback_tick_p90_us']:.0f} us, {result['playback_ticks']} ticks)")  # fmt: skip
        for part, values in result["parts_median_p90_us"].items():
            print(f"    {part:<28} median {values['median']:7.1f} us   p90 {values['p90']:7.1f} us")
    worst = max(r["playback_tick_median_us"] for r in data["fields"].values())
    print(f"worst median tick {worst:.0f} us: {'within' if worst < TARGET_US else 'ABOVE'} the {TARGET_US:.0f} us target")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(data, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
