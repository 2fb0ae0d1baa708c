"""Control-tick timing per arm (Baxter's right and left arms, Franka Panda, UR5): primitive step + kinematics + IK step, median per tick.

The target is a median under 0.5 ms, so that 1 kHz control is possible. On every arm of
``robots.arms`` (``--arms`` to choose), two fields are timed, each during real closed-loop
playbacks (the ticks' wall times that ``robots.playback.play`` records) and part by part in
tight loops:

- ``draw``: the draw demo's field on that arm's table (a 2-D LASA primitive on a plane + a held
  orientation; the LASA primitive has no time law);
- ``pose``: a pose primitive (``cdsp.learn.pose.fit_pose``) learned from the shipped
  pick_and_place recordings moved into that arm's task workspace (``robots.arm.Arm.task_pose``),
  both parts with their time laws (the orientation's coupled).

Each field is played twice for 10 s: timed (the default tick: the primitive's rollout step,
time law and coupling on the tick's clock, ``robots.fields.tick_stepper``) and with the
untimed field (``timed=False``, its twist). The timed step is also timed alone, replayed over
the timed playback's poses (its cost changes along the motion: ``ceil(rho)`` sub-steps while
the law runs, the field alone afterwards).

    python benchmarks/tick_timing.py --out benchmarks/results/tick_timing.json

Writes a JSON file with the medians (and 90th percentiles) in microseconds and what else was
running (load averages before and after, the busiest processes), and prints a table. Wall
times depend on the machine and its load: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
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
from robots.arm import Arm
from robots.arms import ARM_DESCRIPTIONS
from robots.demos.draw import pen_quaternion, table
from robots.demos.pose_task import DATA_DIR, in_task_workspace, read_demonstrations
from robots.fields import HeldOrientation, PlanarField, tick_stepper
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


def _fields(arm: Arm, lasa: tuple[list, object]) -> dict[str, tuple[object, np.ndarray, np.ndarray]]:
    """name -> (field, start position, start quaternion), on ``arm``'s task workspace (``lasa``: Sshape's demonstrations and primitive)."""
    demos, primitive = lasa
    points = np.concatenate([d.x for d in demos])
    low, high = points.min(axis=0), points.max(axis=0)
    center, axes = table(arm)
    scale = 0.2 * arm.description.workspace.scale / float(np.max(high - low))
    plane = PlanarField(primitive, center - scale * axes @ ((low + high) / 2.0), axes, scale=scale)
    draw = HeldOrientation(plane, pen_quaternion(arm))
    pose_demos = in_task_workspace(arm, read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0))
    pose = fit_pose(pose_demos)
    return {
        "draw": (draw, plane.to_world(demos[0].start), draw.goal_quaternion),
        "pose": (pose, pose_demos[0].start_position, pose_demos[0].start_quaternion),
    }


def tick_record(arm: Arm, ik: DifferentialIK, field: object, start_q: np.ndarray, repeats: int,
                extra_parts: Callable[..., dict[str, tuple[float, float]]] | None = None, *,
                timed: bool = False) -> tuple[object, dict]:  # fmt: skip
    """One field's tick: a 10 s closed-loop playback from ``start_q`` (its ticks' wall times), then each part
    of a tick from mid-motion timed in a tight loop (:func:`_loop_us`).

    ``timed``: the playback's tick steps the primitive's rollout (``play(timed=True)``, the
    default of ``robots.playback.play``); the parts in the tight loops time the untimed twist,
    whose cost does not depend on the clock. ``extra_parts(q, jacobian, twist, problem)`` may time
    more parts. Returns the playback's report and the record (``benchmarks/export_timing.py``
    times its Python and compiled fields with it, untimed).
    """
    report = play(arm, field, start_q, stop_when_converged=False, duration=10.0, timed=timed)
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
        "playback_timed": bool(report.timed),
        "playback_ticks": int(ticks.size),
        "playback_tick_median_us": float(np.median(ticks)),
        "playback_tick_p90_us": float(np.percentile(ticks, 90)),
        "parts_median_p90_us": {k: {"median": m, "p90": p90} for k, (m, p90) in parts.items()},
    }


def replayed_step_us(arm: Arm, field: object, report: object) -> dict[str, float]:
    """The timed step alone: a fresh stepper fed a timed playback's poses (its events replayed), each call timed [us]."""
    stepper = tick_stepper(field, report.position[0], report.quaternion[0], report.dt)
    times = np.empty(len(report.t))
    for k in range(len(report.t)):
        if k in report.push_ticks:
            stepper.push(report.position[k], report.quaternion[k])
        start = time.perf_counter()
        stepper.twist(report.position[k], report.quaternion[k])
        times[k] = time.perf_counter() - start
    times *= 1e6
    return {"median": float(np.median(times)), "p90": float(np.percentile(times, 90)), "max": float(times.max())}


def busiest_processes(count: int = 8) -> list[str]:
    """What else was running: the processes using the most CPU (``ps``), this one excluded."""
    try:
        done = subprocess.run(["ps", "-eo", "pcpu,pid,args", "--sort=-pcpu"], capture_output=True, text=True, timeout=10,
                              check=False)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return []
    rows = [line.strip()[:140] for line in done.stdout.splitlines()[1:] if line.strip()]
    return [row for row in rows if row.split()[1] != str(os.getpid())][:count]


def _arm(name: str) -> Arm:
    from robots.arm import load_arm

    description = ARM_DESCRIPTIONS[name]
    return load_arm(description.robot, description.side)


def measure(repeats: int, arm_names: Sequence[str] = tuple(ARM_DESCRIPTIONS)) -> dict:
    """All timings, as a JSON-able dict (``arm_names``: keys of ``robots.arms.ARM_DESCRIPTIONS``)."""
    load_before, busy_before = os.getloadavg(), busiest_processes()
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    demos = load_lasa("Sshape")
    lasa = (demos, cdsp.fit(demos))
    arms = {}
    for arm_name in arm_names:
        arm = _arm(arm_name)
        ik = DifferentialIK(arm, dt=0.01)

        def daqp(q, jacobian, twist, problem) -> dict[str, tuple[float, float]]:
            solve = lambda: qpsolvers.solve_qp(problem.P, problem.c, lb=problem.lower, ub=problem.upper, solver="daqp")  # noqa: E731
            return {"DAQP on the same problem": _loop_us(solve, repeats)}

        results = {}
        for name, (field, position, quaternion) in _fields(arm, lasa).items():
            start = reach(arm, position, quaternion)
            if not start.converged:
                raise SystemExit(f"{arm_name} {name}: the start pose cannot be reached: {start.message}")
            start_q = start.q[-1]
            report, record = tick_record(arm, ik, field, start_q, repeats, daqp, timed=True)
            untimed = play(arm, field, start_q, stop_when_converged=False, duration=10.0, timed=False).tick_seconds * 1e6
            record["untimed_field_playback"] = {"playback_tick_median_us": float(np.median(untimed)),
                                                "playback_tick_p90_us": float(np.percentile(untimed, 90))}  # fmt: skip
            record["timed_step_replayed_us"] = replayed_step_us(arm, field, report)
            record["joints"] = arm.n_joints
            record["frame"] = arm.frame_name
            results[name] = record
        arms[arm_name] = results
    return {
        "started": started,
        "target_median_us": TARGET_US,
        "control_rate_hz": 100.0,
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count()},  # fmt: skip
        "what_else_was_running": {"load_average_1_5_15_min_before": list(load_before),
                                  "load_average_1_5_15_min_after": list(os.getloadavg()),
                                  "busiest_processes_before": busy_before,
                                  "busiest_processes_after": busiest_processes()},  # fmt: skip
        "arms": arms,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print a table, write the JSON file."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="benchmarks/results/tick_timing.json", help="JSON file to write")
    parser.add_argument("--repeats", type=int, default=3000, help="calls per timed part")
    parser.add_argument("--arms", default=",".join(ARM_DESCRIPTIONS),
                        help=f"comma-separated arms (default all: {','.join(ARM_DESCRIPTIONS)})")
    args = parser.parse_args(argv)
    names = [name for name in args.arms.split(",") if name]
    unknown = [name for name in names if name not in ARM_DESCRIPTIONS]
    if unknown or not names:
        parser.error(f"unknown arm(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(ARM_DESCRIPTIONS)}")
    data = measure(args.repeats, names)
    for arm_name, fields in data["arms"].items():
        for name, result in fields.items():
            untimed = result["untimed_field_playback"]
            step = result["timed_step_replayed_us"]
            print(f"{arm_name} {name}: playback tick median {result['playback_tick_median_us']:.0f} us timed "
                  f"(p90 {result['playback_tick_p90_us']:.0f} us, {result['playback_ticks']} ticks), "
                  f"{untimed['playback_tick_median_us']:.0f} us with the untimed field; "
                  f"timed step alone median {step['median']:.0f} us (p90 {step['p90']:.0f})")  # fmt: skip
            for part, values in result["parts_median_p90_us"].items():
                print(f"    {part:<28} median {values['median']:7.1f} us   p90 {values['p90']:7.1f} us")
    worst = max(r["playback_tick_median_us"] for fields in data["arms"].values() for r in fields.values())
    print(f"worst median tick {worst:.0f} us: {'within' if worst < TARGET_US else 'ABOVE'} the {TARGET_US:.0f} us target")
    running = data["what_else_was_running"]
    print(f"load average before {running['load_average_1_5_15_min_before'][0]:.2f}, "
          f"after {running['load_average_1_5_15_min_after'][0]:.2f} (1 min)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(data, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
