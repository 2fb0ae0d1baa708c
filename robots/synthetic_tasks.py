"""Synthetic pose recordings of three tasks, made by driving the simulated Baxter arm.

These are **synthetic** demonstrations, not human recordings. They stand in for kinesthetic
teaching where no real recording ships with the project (for a real one, see the pour demo's
``--data ../shared/data/robottasks/pouring.npy``). How one demonstration is made:

1. A task is a few key poses of the right gripper in Baxter's base frame (:data:`TASKS`):
   ``pour`` (carry a bottle over a cup while tilting it 80 degrees), ``pick_and_place``
   (lift, carry, turn 90 degrees about the vertical, put down), ``insert_wire`` (bring a
   wire end to a socket, pitch the gripper, push it in 4 cm along the approach axis).
2. Each demonstration perturbs the start pose (a few cm, a few degrees) and the via poses,
   and draws its own duration: people never repeat a motion exactly. The final pose is the
   same for every demonstration (the goal).
3. The reference moves along a smooth curve through the key positions (a cubic spline in a
   normalised path parameter) with a minimum-jerk time law ``10 s^3 - 15 s^4 + 6 s^5``: the
   bell-shaped speed profile of human reaching (Flash & Hogan 1985). The orientation turns
   with the same law (spherical interpolation between key orientations). A slow "hand
   tremor" (a few sinusoids, 1-2 mm) is added, fading out at the goal.
4. The simulated arm tracks the reference at 100 Hz (feed-forward + proportional feedback
   through :class:`robots.ik.DifferentialIK`, joint limits kept), and its forward-kinematics
   gripper pose is recorded, with white sensor noise (0.3 mm, 0.003 rad) that also fades at
   the goal. The record is resampled to ``n_samples`` points.

Output: one ``.npy`` per task, shape (n_demos, n_samples, 8), columns
``t, px, py, pz, qw, qx, qy, qz`` (seconds, metres, unit quaternion scalar first), read by
``cdsp.recordings.read_recordings(..., columns="t,px,py,pz,qw,qx,qy,qz")``.

    python demos/record_tasks.py --out robots/demos/data     # regenerates the shipped files
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import scipy.interpolate

from cdsp.exceptions import ParameterError
from cdsp.spaces import quaternion as quat
from robots.arm import Arm
from robots.arms import REFERENCE_DOWN
from robots.baxter import BaxterArm
from robots.ik import DifferentialIK
from robots.playback import reach

#: Columns of the written arrays.
COLUMNS = "t,px,py,pz,qw,qx,qy,qz"

_DOWN = np.array(REFERENCE_DOWN)  # gripper z pointing down, untucked yaw


def _turn(axis: Sequence[float], angle: float, q: np.ndarray = _DOWN) -> np.ndarray:
    """``q`` turned by ``angle`` [rad] about a world ``axis``."""
    axis = np.asarray(axis, dtype=np.float64)
    return quat.multiply(quat.from_rotation_vector(axis / np.linalg.norm(axis) * angle), q)


@dataclasses.dataclass(frozen=True)
class Task:
    """Key poses of a task (right arm, base frame): positions (k, 3) [m], quaternions (k, 4) wxyz.

    Attributes:
        name: the task.
        positions: the start, via points and the goal.
        quaternions: one per key position.
        duration: mean duration [s].
        description: one line.
    """

    name: str
    positions: tuple[tuple[float, float, float], ...]
    quaternions: tuple[np.ndarray, ...]
    duration: float
    description: str


TASKS = {
    "pour": Task(
        "pour",
        ((0.60, -0.48, -0.02), (0.64, -0.34, 0.10), (0.70, -0.18, 0.12)),
        (_DOWN, _turn((1, 0, 0), 0.5), _turn((1, 0, 0), 1.4)),
        4.0,
        "carry a bottle over a cup while tilting it 80 degrees",
    ),
    "pick_and_place": Task(
        "pick_and_place",
        ((0.62, -0.50, -0.06), (0.64, -0.38, 0.10), (0.72, -0.18, 0.06), (0.74, -0.12, -0.06)),
        (_DOWN, _DOWN, _turn((0, 0, 1), 1.2), _turn((0, 0, 1), 1.57)),
        5.0,
        "lift an object, carry it, turn it 90 degrees about the vertical and put it down",
    ),
    "insert_wire": Task(
        "insert_wire",
        # The last segment runs 4 cm along the tilted tool axis (0, sin 0.7, -cos 0.7).
        ((0.58, -0.42, 0.08), (0.66, -0.30, 0.04), (0.72, -0.2458, 0.0106), (0.72, -0.22, -0.02)),
        (_DOWN, _turn((1, 0, 0), 0.4), _turn((1, 0, 0), 0.7), _turn((1, 0, 0), 0.7)),
        4.5,
        "bring a wire end to a socket, pitch the gripper, push it in 4 cm",
    ),
}


def _minimum_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _slerp_keys(keys: np.ndarray, knots: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Piecewise spherical interpolation of key quaternions (k, 4) at path parameters s."""
    keys = quat.make_continuous(keys)
    out = np.empty((len(s), 4))
    segment = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(knots) - 2)
    for i, (j, value) in enumerate(zip(segment, s, strict=True)):
        u = (value - knots[j]) / (knots[j + 1] - knots[j])
        relative = quat.log(quat.multiply(keys[j + 1], quat.conjugate(keys[j])))
        out[i] = quat.multiply(quat.exp(u * relative), keys[j])
    return out


def reference(task: Task, rng: np.random.Generator, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One perturbed reference: times (n,) [s], positions (n, 3) [m], quaternions (n, 4)."""
    positions = np.array(task.positions, dtype=np.float64)
    keys = np.array(task.quaternions, dtype=np.float64)
    positions[:-1] += rng.normal(scale=0.015, size=positions[:-1].shape) * np.linspace(2.0, 1.0, len(positions) - 1)[:, None]
    for i in range(len(keys) - 1):
        keys[i] = quat.multiply(quat.from_rotation_vector(rng.normal(scale=0.05, size=3)), keys[i])
    duration = task.duration * rng.uniform(0.85, 1.15)
    t = np.arange(0.0, duration + dt / 2, dt)
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    knots = chord / chord[-1]
    s = _minimum_jerk(t / duration)
    path = scipy.interpolate.CubicSpline(knots, positions, bc_type="clamped")(s)
    fade = (1.0 - s)[:, None]
    freqs = rng.uniform(0.8, 2.5, size=(3, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(3, 3))
    tremor = sum(0.0015 * np.sin(2 * np.pi * freqs[k] * t[:, None] + phases[k]) for k in range(3)) / 3
    return t, path + fade * tremor, _slerp_keys(keys, knots, s)


def record(task: Task, arm: Arm, rng: np.random.Generator, *, dt: float = 0.01, n_samples: int = 300, settle: float = 0.5) -> np.ndarray:
    """Drive the arm along one perturbed reference and record its gripper poses.

    Returns:
        shape (n_samples, 8): ``t, px, py, pz, qw, qx, qy, qz``.
    """
    t_ref, p_ref, q_ref = reference(task, rng, dt)
    approach = reach(arm, p_ref[0], q_ref[0], dt=dt)
    if not approach.converged:
        raise ParameterError(f"{task.name}: the start pose cannot be reached: {approach.message}")
    q = approach.q[-1]
    ik = DifferentialIK(arm, dt=dt)
    gain = 10.0  # [1/s] proportional tracking
    n_settle = int(settle / dt)
    recorded_p, recorded_q = [], []
    for i in range(len(t_ref) + n_settle):
        k = min(i, len(t_ref) - 1)
        k_next = min(k + 1, len(t_ref) - 1)
        position, orientation, jacobian = arm.pose_and_jacobian(q)
        recorded_p.append(position)
        recorded_q.append(orientation)
        v = (p_ref[k_next] - p_ref[k]) / dt + gain * (p_ref[k] - position)
        omega = quat.angular_velocity(q_ref[k], q_ref[k_next], dt) - gain * quat.to_rotation_vector(
            quat.multiply(orientation, quat.conjugate(q_ref[k]))
        )
        q = q + dt * ik.step(q, np.concatenate([v, omega]), jacobian).qdot
    t = dt * np.arange(len(recorded_p))
    p = np.array(recorded_p)
    qs = quat.make_continuous(np.array(recorded_q))
    # The recorder marks the goal: the last sample is the task's goal pose exactly, reached
    # by a correction that fades in over the settling time (at most the tracking error).
    goal_p, goal_q = np.array(task.positions[-1]), np.array(task.quaternions[-1])
    miss = float(np.linalg.norm(p[-1] - goal_p)), float(quat.distance(qs[-1], goal_q))
    if miss[0] > 2e-3 or miss[1] > 0.02:
        raise ParameterError(f"{task.name}: the arm ended {1e3 * miss[0]:.1f} mm and {miss[1]:.3f} rad from the goal pose")
    goal_q = goal_q if goal_q @ qs[-1] >= 0 else -goal_q
    ramp = np.clip((t - t[len(t_ref) - 1]) / settle, 0.0, 1.0)[:, None]
    p = p + ramp * (goal_p - p[-1])
    correction = quat.log(quat.multiply(goal_q, quat.conjugate(qs[-1])))
    qs = quat.multiply(quat.exp(ramp * correction), qs)
    # Sensor noise, fading out at the goal.
    fade = (1.0 - ramp) * (1.0 - t / t[-1])[:, None]
    p = p + fade * rng.normal(scale=3e-4, size=p.shape)
    qs = quat.multiply(quat.exp(fade * rng.normal(scale=1.5e-3, size=(len(t), 3))), qs)
    # Resample to n_samples on the record's own clock.
    t_out = np.linspace(0.0, t[-1], n_samples)
    p_out = np.column_stack([np.interp(t_out, t, p[:, j]) for j in range(3)])
    q_out = np.column_stack([np.interp(t_out, t, qs[:, j]) for j in range(4)])
    q_out /= np.linalg.norm(q_out, axis=1, keepdims=True)
    q_out[-1] = goal_q
    p_out[-1] = goal_p
    return np.column_stack([t_out, p_out, q_out])


def record_task(name: str, *, n_demos: int = 6, n_samples: int = 300, seed: int = 0) -> np.ndarray:
    """All demonstrations of one task: shape (n_demos, n_samples, 8) (see :data:`COLUMNS`)."""
    task = TASKS[name]
    arm = BaxterArm("right")
    rng = np.random.default_rng(seed)
    return np.stack([record(task, arm, rng, n_samples=n_samples) for _ in range(n_demos)])


def main(argv: Sequence[str] | None = None) -> int:
    """Write ``<task>.npy`` for every task into ``--out``."""
    parser = argparse.ArgumentParser(description="Record synthetic pose demonstrations on the simulated Baxter arm.")
    parser.add_argument("--out", default=str(Path(__file__).parent / "demos" / "data"), help="output folder")
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated, from {', '.join(TASKS)}")
    parser.add_argument("--demos", type=int, default=6, help="demonstrations per task")
    parser.add_argument("--samples", type=int, default=300, help="samples per demonstration")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    names = [n for n in args.tasks.split(",") if n]
    unknown = [n for n in names if n not in TASKS]
    if unknown:
        print(f"error: unknown task(s) {', '.join(unknown)}; valid: {', '.join(TASKS)}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(names):
        data = record_task(name, n_demos=args.demos, n_samples=args.samples, seed=args.seed + k)
        path = out / f"{name}.npy"
        temporary = path.with_name(f".{path.name}.tmp")
        with open(temporary, "wb") as handle:
            np.save(handle, data)
        temporary.replace(path)
        print(f"{path}: {data.shape[0]} synthetic demonstrations x {data.shape[1]} samples, "
              f"{data[:, -1, 0].min():.1f}-{data[:, -1, 0].max():.1f} s ({TASKS[name].description})")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
