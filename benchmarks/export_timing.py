"""The exported C field against the Python field: per state, batched, and in the whole control tick.

One run measures, for the models the demos and ``benchmarks/tick_timing.py`` use (a LASA
"Sshape" position model, cdsp and cdsp-sd, and a pose model from the shipped pick_and_place
recordings; the pose's orientation part on its own too):

- **per state**: the Python field (``velocity`` / ``angular_velocity`` / ``twist``), the
  compiled field called from Python (:mod:`cdsp.export.fields`, one ctypes call), and the
  compiled field called from C (the generated rollout program's ``--time``): medians over
  blocks of calls;
- **batched throughput** on one core (one thread): the Python field on an (n, d) array and the
  compiled ``_batch`` function (one C loop), in states per second;
- **the whole control tick** (forward kinematics + field twist + IK step, as
  ``robots.playback`` runs it) with the Python and the compiled field, in a tight loop and
  over a closed-loop playback, for the draw field (the 2-D model on a plane, the held pen
  orientation in Python) and the pose model (its twist in one C call), with its parts; then
  the **compiled tick** (``robots.compiled_tick``: kinematics, twist and the IK's QP in one C
  call, DAQP from Python only when a bound is active) of both fields, which is what the
  whole-tick target is measured on; and for the pose model the timed tick on the compiled
  field (its time law in Python around it, the default of ``--compiled``).

    python benchmarks/export_timing.py --out benchmarks/results/export_timing.json

The JSON records medians [us], ratios, the targets (compiled field <= 2 us per state, batched
>= 5e6 states/s per core, whole tick median <= 50 us with the compiled field) and whether each
was met, and what else was running (load averages before and after, the busiest processes).
Wall times depend on the machine and its load: the compiled per-state and batched figures are
also given in this process's CPU time (``*_cpu_*``, ``met_*_in_cpu_time``), what a core spent on
them whatever else ran; the targets are judged on the wall times.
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
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits
from tick_timing import _loop_us, busiest_processes, replayed_step_us, tick_record

import cdsp
from cdsp.datasets.lasa import load_lasa
from cdsp.export import (
    CompiledPoseField,
    compile_primitive,
    compiled_field,
    compiled_primitive,
    position_field,
)
from cdsp.export.fields import CompiledOrientationField
from cdsp.io import write_json_atomic
from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots.baxter import BaxterArm
from robots.compiled_tick import CompiledTick, compile_tick
from robots.demos.draw import TABLE_AXES, TABLE_CENTER, pen_quaternion
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.fields import HeldOrientation, PlanarField
from robots.ik import DifferentialIK
from robots.playback import play, reach

TARGETS = {"compiled_field_us_per_state": 2.0, "batched_states_per_s_per_core": 5e6, "whole_tick_median_us": 50.0}


def _block_us(function: Callable[[], object], calls: int, blocks: int, clock: Callable[[], float] = time.perf_counter) -> float:
    """Median over ``blocks`` of the mean time [us] of ``calls`` calls (no timer inside a call).

    ``clock``: wall time (``time.perf_counter``, the figures and the targets), or this process's
    CPU time (``time.process_time``: what a core spent on it, without the time the other jobs
    of a busy machine took the core away).
    """
    for _ in range(min(calls, 200)):
        function()
    times = []
    for _ in range(blocks):
        start = clock()
        for _ in range(calls):
            function()
        times.append((clock() - start) / calls)
    return float(np.median(times) * 1e6)


def _throughput(function: Callable[[], object], n: int, repeats: int, clock: Callable[[], float] = time.perf_counter) -> float:
    """Median states per second of ``function`` evaluating ``n`` states (``clock`` as in :func:`_block_us`)."""
    function()
    times = []
    for _ in range(repeats):
        start = clock()
        function()
        times.append(clock() - start)
    return float(n / np.median(times))


def _cpu_figures(row: dict[str, Any], per_state: Callable[[], object], batch: Callable[[], object], n: int,
                 calls: int, blocks: int) -> None:  # fmt: skip
    """The compiled figures again in CPU time (:func:`_block_us`), into ``row``."""
    row["compiled_from_python_cpu_us"] = _block_us(per_state, calls, blocks, time.process_time)
    row["compiled_batch_cpu_states_per_s"] = _throughput(batch, n, 7, time.process_time)


def _c_ns_per_eval(library: Any, evaluations: int, runs: int) -> float:
    """The generated rollout program's ``--time``: ns per field evaluation from C, median of ``runs``."""
    program = library.directory / library.manifest.program
    values = []
    for _ in range(runs):
        done = subprocess.run([str(program), "--time", str(evaluations)], capture_output=True, text=True, check=True)
        values.append(float(done.stdout.split("ns_per_eval=")[1].split()[0]))
    return float(np.median(values))


def _machine() -> dict[str, Any]:
    model = ""
    try:
        model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("model name")), "")  # fmt: skip
    except OSError:
        pass
    compiler = subprocess.run(["cc", "--version"], capture_output=True, text=True, check=False).stdout.splitlines()
    import casadi

    return {"python": platform.python_version(), "processor": model or platform.machine(), "cpus": os.cpu_count(),
            "compiler": compiler[0] if compiler else None, "casadi": casadi.__version__, "numpy": np.__version__}


def _models() -> dict[str, Any]:
    demos = load_lasa("Sshape")
    pose_demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
    return {
        "demos": demos,
        "pose_demos": pose_demos,
        "sshape": cdsp.fit(demos),
        "sshape_sd": cdsp.fit(demos, method="cdsp-sd"),
        "pose": fit_pose(pose_demos),
    }


def _field_rows(models: dict[str, Any], libraries: dict[str, Any], calls: int, blocks: int, batch: int) -> dict[str, Any]:
    """Per state and batched: Python and compiled, per field."""
    rng = np.random.default_rng(0)
    rows = {}
    for key in ("sshape", "sshape_sd"):
        primitive, library = models[key], libraries[key]
        field = position_field(library)
        box = np.concatenate([d.x for d in models["demos"]])
        low, high = box.min(axis=0), box.max(axis=0)
        states = low + rng.random((batch, 2)) * (high - low)
        python_states = states[: batch // 20]
        x = states[0]
        rows[f"{key} (2-D, K={primitive.n_components}, velocity)"] = {
            "python_us": _block_us(lambda p=primitive, x=x: p.velocity(x), calls // 20, blocks),
            "compiled_from_python_us": _block_us(lambda f=field, x=x: f.velocity(x), calls, blocks),
            "compiled_from_c_us": _c_ns_per_eval(library, 2_000_000, 5) * 1e-3,
            "python_batch_states_per_s": _throughput(lambda p=primitive, s=python_states: p.velocity(s), len(python_states), 7),
            "compiled_batch_states_per_s": _throughput(lambda f=field, s=states: f.velocity(s), batch, 7),
        }
        _cpu_figures(rows[f"{key} (2-D, K={primitive.n_components}, velocity)"], lambda f=field, x=x: f.velocity(x),
                     lambda f=field, s=states: f.velocity(s), batch, calls, blocks)  # fmt: skip
    pose, library = models["pose"], libraries["pose"]
    field = CompiledPoseField(library)
    position = pose.goal_position + 0.15 * rng.uniform(-1.0, 1.0, (batch, 3))
    turns = quat.from_rotation_vector(rng.normal(size=(batch, 3)) * 0.5)
    quaternion = quat.multiply(turns, pose.goal_quaternion)
    p0, q0 = position[0], quaternion[0]
    n_python = batch // 20
    pose_key = f"pose twist (position K={pose.position.n_components}, orientation K={pose.orientation.field.n_components})"
    rows[pose_key] = {
        "python_us": _block_us(lambda: pose.twist(p0, q0), calls // 20, blocks),
        "compiled_from_python_us": _block_us(lambda: field.twist(p0, q0), calls, blocks),
        "compiled_from_c_us": _c_ns_per_eval(library, 1_000_000, 5) * 1e-3,
        "python_batch_states_per_s": _throughput(
            lambda: (pose.position.velocity(position[:n_python]), pose.orientation.angular_velocity(quaternion[:n_python])),
            n_python, 7),
        "compiled_batch_states_per_s": _throughput(
            lambda: library.evaluate("twist", position, quaternion, goal_x=pose.goal_position, goal_q=pose.goal_quaternion),
            batch, 7),
    }  # fmt: skip
    _cpu_figures(rows[pose_key], lambda: field.twist(p0, q0),
                 lambda: library.evaluate("twist", position, quaternion, goal_x=pose.goal_position, goal_q=pose.goal_quaternion),
                 batch, calls, blocks)  # fmt: skip
    orientation = CompiledOrientationField(library, prefix="orientation_")
    orientation_key = f"orientation angular velocity (K={pose.orientation.field.n_components})"
    rows[orientation_key] = {
        "python_us": _block_us(lambda: pose.orientation.angular_velocity(q0), calls // 20, blocks),
        "compiled_from_python_us": _block_us(lambda: orientation.angular_velocity(q0), calls, blocks),
        "python_batch_states_per_s": _throughput(lambda: pose.orientation.angular_velocity(quaternion[:n_python]), n_python, 7),
        "compiled_batch_states_per_s": _throughput(lambda: orientation.angular_velocity(quaternion), batch, 7),
    }
    _cpu_figures(rows[orientation_key], lambda: orientation.angular_velocity(q0),
                 lambda: orientation.angular_velocity(quaternion), batch, calls, blocks)  # fmt: skip
    for row in rows.values():
        row["per_state_ratio_python_over_compiled"] = row["python_us"] / row["compiled_from_python_us"]
        row["batch_ratio_compiled_over_python"] = row["compiled_batch_states_per_s"] / row["python_batch_states_per_s"]
    return rows


def _tick_fields(models: dict[str, Any], libraries: dict[str, Any], arm: BaxterArm) -> dict[str, dict[str, Any]]:
    """name -> {"python": field, "compiled": field, "start": (position, quaternion)}, as the demos build them."""
    demos = models["demos"]
    points = np.concatenate([d.x for d in demos])
    low, high = points.min(axis=0), points.max(axis=0)
    scale = 0.2 / float(np.max(high - low))
    axes = np.array(TABLE_AXES)
    origin = np.array(TABLE_CENTER) - scale * axes @ ((low + high) / 2.0)
    pen = pen_quaternion(arm)
    plane = PlanarField(models["sshape"], origin, axes, scale=scale)
    compiled_plane = PlanarField(position_field(libraries["sshape"]), origin, axes, scale=scale)
    pose_demos = models["pose_demos"]
    return {
        "draw (2-D field on a plane, pen orientation held in Python)": {
            "python": HeldOrientation(plane, pen), "compiled": HeldOrientation(compiled_plane, pen),
            "start": (plane.to_world(demos[0].start), pen)},
        "pose (twist in one call)": {
            "python": models["pose"], "compiled": compiled_field(libraries["pose"]),
            "timed": compiled_primitive(libraries["pose"], models["pose"]),
            "start": (pose_demos[0].start_position, pose_demos[0].start_quaternion)},
    }  # fmt: skip


def compiled_tick_record(arm: BaxterArm, tick: CompiledTick, start_q: np.ndarray, repeats: int) -> tuple[Any, dict]:
    """The compiled tick (:mod:`robots.compiled_tick`), untimed: a 10 s playback, then its parts in tight loops.

    The parts: the one C call alone (kinematics, twist, QP and its unconstrained minimiser),
    and the whole tick as ``play`` calls it (:meth:`CompiledTick.control`: the call, the copies,
    the ``IkStep``, and DAQP when a bound is active), from mid-motion and from a configuration
    where a bound is active (a joint near its limit) if the playback met one.
    """
    report = play(arm, tick, start_q, stop_when_converged=False, duration=10.0, timed=False)
    ticks = report.tick_seconds * 1e6
    q = report.q[len(report.q) // 4]
    packed = tick._tick  # the packed call and its buffers
    function, pointers, inputs, outputs = packed.function, packed.pointers, packed.inputs["q"], packed.buffer_out
    inside = packed.slices["inside"]

    def bound_active(joints: np.ndarray) -> bool:
        inputs[:] = joints
        function(*pointers)
        return bool(outputs[inside][0] < 0.5)

    active = [k for k, joints in enumerate(report.q) if bound_active(joints)]
    parts = {"one C call (kinematics, twist, QP, minimiser)": _loop_us(lambda: function(*pointers), repeats),
             "whole tick (loop)": _loop_us(lambda: tick.control(q), repeats)}  # fmt: skip
    q_bound = report.q[active[len(active) // 2]] if active else None
    if q_bound is None:  # none met: the mid-motion configuration with its first joint 1e-4 rad from its upper limit
        candidate = q.copy()
        candidate[0] = arm.limits.upper[0] - 1e-4
        q_bound = candidate if bound_active(candidate) else None
    if q_bound is not None:
        parts["whole tick, a bound active (C call + DAQP)"] = _loop_us(lambda: tick.control(q_bound), repeats)
    return report, {
        "playback_timed": bool(report.timed),
        "playback_ticks": int(ticks.size),
        "playback_tick_median_us": float(np.median(ticks)),
        "playback_tick_p90_us": float(np.percentile(ticks, 90)),
        "ticks_with_an_active_bound": len(active),
        "parts_median_p90_us": {k: {"median": m, "p90": p90} for k, (m, p90) in parts.items()},
    }


def _tick_rows(models: dict[str, Any], libraries: dict[str, Any], repeats: int) -> dict[str, Any]:
    """The whole tick with the Python field, the compiled field (in the Python tick) and the compiled tick.

    The first two measured as ``benchmarks/tick_timing.py`` does (untimed); the compiled tick
    by :func:`compiled_tick_record`; for the pose model also the timed tick on the compiled
    field (its time law in Python around it, what ``--compiled`` plays by default).
    """
    arm = BaxterArm("right")
    ik = DifferentialIK(arm, dt=0.01)
    rows = {}
    for name, fields in _tick_fields(models, libraries, arm).items():
        start_q = reach(arm, *fields["start"]).q[-1]
        row: dict[str, Any] = {}
        for which in ("python", "compiled"):
            report, record = tick_record(arm, ik, fields[which], start_q, repeats)
            row[which] = {"playback_status": report.status, "playback_final_position_error_m": report.final_position_error,
                          **record}  # fmt: skip
        tic = time.perf_counter()
        tick = compile_tick(arm, fields["python"], ik, name="tick")
        build_seconds = time.perf_counter() - tic
        report, record = compiled_tick_record(arm, tick, start_q, repeats)
        python_run = play(arm, fields["python"], start_q, stop_when_converged=False, duration=10.0, timed=False)
        row["compiled_tick"] = {"playback_status": report.status, "playback_final_position_error_m": report.final_position_error,
                                "export_and_build_s": build_seconds,
                                "max_joint_difference_from_the_python_tick_rad": float(np.max(np.abs(report.q - python_run.q))),
                                **record}  # fmt: skip
        if "timed" in fields:
            report, record = tick_record(arm, ik, fields["timed"], start_q, repeats, timed=True)
            row["timed_on_the_compiled_field"] = {"playback_status": report.status, **record,
                                                  "timed_step_replayed_us": replayed_step_us(arm, fields["timed"], report)}  # fmt: skip
            # the timed compiled tick: the kinematics and the IK in C around the rollout step in Python
            timed_run = play(arm, tick, start_q, stop_when_converged=False, duration=10.0)
            python_timed = play(arm, fields["python"], start_q, stop_when_converged=False, duration=10.0)
            ticks = timed_run.tick_seconds * 1e6
            row["timed_compiled_tick"] = {
                "playback_status": timed_run.status, "playback_timed": bool(timed_run.timed),
                "playback_tick_median_us": float(np.median(ticks)), "playback_tick_p90_us": float(np.percentile(ticks, 90)),
                "python_timed_playback_tick_median_us": float(np.median(python_timed.tick_seconds * 1e6)),
                "timed_step_replayed_us": replayed_step_us(arm, tick, timed_run),
                "max_joint_difference_from_the_python_timed_tick_rad": float(np.max(np.abs(timed_run.q - python_timed.q))),
            }  # fmt: skip
        python, compiled = row["python"], row["compiled"]
        row["whole_tick_ratio_python_over_compiled"] = (python["parts_median_p90_us"]["whole tick (loop)"]["median"]
                                                        / compiled["parts_median_p90_us"]["whole tick (loop)"]["median"])
        row["whole_tick_ratio_python_over_compiled_tick"] = (python["parts_median_p90_us"]["whole tick (loop)"]["median"]
                                                             / row["compiled_tick"]["parts_median_p90_us"]["whole tick (loop)"]["median"])  # fmt: skip
        row["playback_tick_ratio_python_over_compiled"] = python["playback_tick_median_us"] / compiled["playback_tick_median_us"]
        rows[name] = row
    return rows


def measure(calls: int, blocks: int, batch: int, repeats: int) -> dict[str, Any]:
    """Every timing and the targets, as a JSON-able dict."""
    load_before = os.getloadavg()
    busy_before = busiest_processes()
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    tic = time.perf_counter()
    models = _models()
    fit_seconds = time.perf_counter() - tic
    tic = time.perf_counter()
    libraries = {key: compile_primitive(models[key], name=key) for key in ("sshape", "sshape_sd", "pose")}
    export_seconds = time.perf_counter() - tic
    with threadpool_limits(1):  # one core: NumPy's batched evaluation gets no second BLAS thread either
        fields = _field_rows(models, libraries, calls, blocks, batch)
        ticks = _tick_rows(models, libraries, repeats)
    per_state = {name: row["compiled_from_python_us"] for name, row in fields.items()}
    per_state_c = {name: row["compiled_from_c_us"] for name, row in fields.items() if "compiled_from_c_us" in row}
    batched = {name: row["compiled_batch_states_per_s"] for name, row in fields.items()}
    per_state_cpu = {name: row["compiled_from_python_cpu_us"] for name, row in fields.items()}
    batched_cpu = {name: row["compiled_batch_cpu_states_per_s"] for name, row in fields.items()}
    tick = {name: row["compiled_tick"]["parts_median_p90_us"]["whole tick (loop)"]["median"] for name, row in ticks.items()}
    tick_in_python = {name: row["compiled"]["parts_median_p90_us"]["whole tick (loop)"]["median"] for name, row in ticks.items()}
    met = {
        "compiled_field_us_per_state": {
            "called_from_python_us": per_state, "called_from_c_us": per_state_c,
            "met_from_python": max(per_state.values()) <= TARGETS["compiled_field_us_per_state"],
            "met_from_c": max(per_state_c.values()) <= TARGETS["compiled_field_us_per_state"],
            "called_from_python_cpu_us": per_state_cpu,
            "met_from_python_in_cpu_time": max(per_state_cpu.values()) <= TARGETS["compiled_field_us_per_state"]},
        "batched_states_per_s_per_core": {
            "states_per_s": batched, "met": min(batched.values()) >= TARGETS["batched_states_per_s_per_core"],
            "states_per_cpu_s": batched_cpu,
            "met_in_cpu_time": min(batched_cpu.values()) >= TARGETS["batched_states_per_s_per_core"]},
        "whole_tick_median_us": {
            "whole_tick_us": tick, "met": max(tick.values()) <= TARGETS["whole_tick_median_us"],
            "timed_compiled_tick_playback_median_us": {name: row["timed_compiled_tick"]["playback_tick_median_us"]
                                                       for name, row in ticks.items() if "timed_compiled_tick" in row},
            "python_tick_around_the_compiled_field_us": tick_in_python,
            "met_by_the_python_tick_around_the_compiled_field": max(tick_in_python.values()) <= TARGETS["whole_tick_median_us"]},
    }  # fmt: skip
    return {
        "started": started,
        "machine": _machine(),
        "what_else_was_running": {
            "load_average_1_5_15_min_before": list(load_before),
            "load_average_1_5_15_min_after": list(os.getloadavg()),
            "busiest_processes_before": busy_before,
            "busiest_processes_after": busiest_processes(),
        },
        "settings": {
            "calls_per_block": calls, "blocks": blocks, "batch_states": batch, "tick_repeats": repeats, "threads": 1,
            "fit_s": fit_seconds, "export_and_build_s": export_seconds,
        },  # fmt: skip
        "targets": TARGETS,
        "met": met,
        "fields": fields,
        "control_tick": ticks,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print a table, write the JSON file."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="benchmarks/results/export_timing.json", help="JSON file to write")
    parser.add_argument("--calls", type=int, default=20_000, help="compiled calls per timed block (Python: 1/20 of it)")
    parser.add_argument("--blocks", type=int, default=15, help="timed blocks per per-state figure")
    parser.add_argument("--batch", type=int, default=200_000, help="states per batched evaluation (Python: 1/20 of it)")
    parser.add_argument("--repeats", type=int, default=3000, help="calls per timed part of the control tick")
    args = parser.parse_args(argv)
    data = measure(args.calls, args.blocks, args.batch, args.repeats)
    print(f"load average before {data['what_else_was_running']['load_average_1_5_15_min_before']}, after "
          f"{data['what_else_was_running']['load_average_1_5_15_min_after']}")  # fmt: skip
    for name, row in data["fields"].items():
        c_side = f", from C {row['compiled_from_c_us']:.3f} us" if "compiled_from_c_us" in row else ""
        print(f"{name}:\n    per state: Python {row['python_us']:.1f} us, compiled {row['compiled_from_python_us']:.2f} us"
              f"{c_side} ({row['per_state_ratio_python_over_compiled']:.0f}x; in CPU time "
              f"{row['compiled_from_python_cpu_us']:.2f} us)\n"
              f"    batched: Python {row['python_batch_states_per_s']:.3g} states/s, compiled "
              f"{row['compiled_batch_states_per_s']:.3g} states/s ({row['batch_ratio_compiled_over_python']:.0f}x; "
              f"{row['compiled_batch_cpu_states_per_s']:.3g} per CPU second)")
    for name, row in data["control_tick"].items():
        print(f"{name}:")
        for which in ("python", "compiled"):
            part = row[which]
            loop = part["parts_median_p90_us"]
            print(f"    {which:<8} whole tick {loop['whole tick (loop)']['median']:6.1f} us (playback median "
                  f"{part['playback_tick_median_us']:.1f} us); FK {loop['kinematics (FK + Jacobian)']['median']:.1f}, twist "
                  f"{loop['field twist']['median']:.1f}, IK build {loop['IK build']['median']:.1f}, IK solve "
                  f"{loop['IK solve']['median']:.1f} us")  # fmt: skip
        part = row["compiled_tick"]
        loop = part["parts_median_p90_us"]
        bound = loop.get("whole tick, a bound active (C call + DAQP)")
        print(f"    compiled tick: whole tick {loop['whole tick (loop)']['median']:6.1f} us (playback median "
              f"{part['playback_tick_median_us']:.1f} us; the C call {loop['one C call (kinematics, twist, QP, minimiser)']['median']:.1f} us"
              + (f"; with a bound active {bound['median']:.1f} us" if bound else "")
              + f"; {part['ticks_with_an_active_bound']} of {part['playback_ticks']} ticks with a bound active; joints "
              f"{part['max_joint_difference_from_the_python_tick_rad']:.1e} rad from the Python tick's)")  # fmt: skip
        if "timed_on_the_compiled_field" in row:
            part = row["timed_on_the_compiled_field"]
            print(f"    timed tick on the compiled field (the law in Python): playback median "
                  f"{part['playback_tick_median_us']:.1f} us, the timed step alone {part['timed_step_replayed_us']['median']:.1f} us")
            part = row["timed_compiled_tick"]
            print(f"    timed compiled tick (kinematics and IK in C, the law in Python): playback median "
                  f"{part['playback_tick_median_us']:.1f} us (Python timed tick {part['python_timed_playback_tick_median_us']:.1f} us), "
                  f"the timed step alone {part['timed_step_replayed_us']['median']:.1f} us; joints "
                  f"{part['max_joint_difference_from_the_python_timed_tick_rad']:.1e} rad from the Python tick's")
    for target, result in data["met"].items():
        verdict = {key: value for key, value in result.items() if key.startswith("met")}
        print(f"target {target} {TARGETS[target]:g}: {verdict}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(data, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
