"""Closed-loop playback of a task-space field on an arm (:class:`robots.arm.Arm`: Baxter, Panda, UR5).

Each control tick (default 100 Hz):

1. forward kinematics: the gripper pose ``(p, q)`` and Jacobian at the joint angles;
2. the primitive: ``(v, omega) = stepper.twist(p, q)``, the twist that takes the gripper to
   where the primitive's offline ``rollout`` goes in one step from ``(p, q)``: its time law
   (phase advanced by the tick), its coupling and Euler sub-steps included
   (:func:`robots.fields.tick_stepper`; cdsp's ``PosePrimitive.stepper``). With
   ``timed=False``, or for a field without a stepper (:class:`robots.fields.PointAttractor`, a
   compiled field), the untimed field ``field.twist(p, q)`` instead;
3. the IK step (:class:`robots.ik.DifferentialIK`): joint velocities within the limits;
4. explicit Euler: ``q_joints += dt * qdot``.

For a field compiled with the arm's tick (:class:`robots.compiled_tick.CompiledTick`) steps 1
and 3 are C calls around the stepper, and with ``timed=False`` steps 1-3 are one C call: the
same numbers, to rounding.

One primitive, one clock: a push restarts the stepper from the pushed pose and a goal change
restarts the parts whose goal moved, exactly as a rollout's events do, so the gripper follows
the rollout of the same primitive from the same start (same ``dt``, the same events) up to
the IK's tracking error and what the primitive makes of it: the tick does not pull the arm
back onto the rollout's path (tests/robots/test_timed_playback.py measures both).

Because each tick starts from the measured pose, a push (a sudden joint displacement,
:class:`Push`) or a goal change (:class:`GoalChange`) needs no re-planning: the next tick
simply starts from where the arm is, towards the goal in force.

The run ends when the gripper is within tolerance of the goal (after the last event), when
it stalls away from the goal (``"unreachable"``, or ``"singular"`` when the Jacobian is
near-singular; the message names the joints at their limits), or at ``duration``
(``"timeout"``). It never raises for an unreachable goal: the :class:`PlaybackReport` says
what happened, with every tick recorded.

A ``cdsp-sd`` primitive is certified on a region only: when the gripper is outside it at some
tick (a start or a push out of it), :func:`play` warns (:class:`cdsp.exceptions.RegionWarning`)
and the report records the ticks outside (``outside_certified_region``).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError, RegionWarning
from cdsp.spaces import quaternion as quat
from robots._values import finite_float, float_array
from robots.arm import Arm
from robots.fields import (
    PointAttractor,
    TaskSpaceField,
    certified_region_mask,
    not_a_task_space_field,
    tick_stepper,
)
from robots.ik import DifferentialIK
from robots.limits import JointLimits

STATUSES = ("converged", "unreachable", "singular", "timeout")

#: A blocked run whose Jacobian's smallest singular value is below this ends as "singular".
SINGULAR_SIGMA = 0.02


@dataclasses.dataclass(frozen=True)
class Push:
    """A sudden displacement of the arm at ``time`` [s].

    Give exactly one of:
        joint_displacement: shape (n,) [rad], one per joint of the arm, added to the joint angles
            (clipped to the limits).
        gripper_displacement: shape (3,) [m], the gripper is moved by this much (resolved into a
            joint displacement at the moment of the push by a few Gauss-Newton steps on the
            position rows, within the limits; orientation follows the arm).
    """

    time: float
    joint_displacement: Any | None = None
    gripper_displacement: Any | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", finite_float(self.time, "Push.time"))
        if (self.joint_displacement is None) == (self.gripper_displacement is None):
            raise ParameterError("a Push needs exactly one of joint_displacement (n,) or gripper_displacement (3,)")
        for name, size in (("joint_displacement", None), ("gripper_displacement", 3)):
            value = getattr(self, name)
            if value is not None:
                value = float_array(value, f"Push.{name}")
                wrong = value.ndim != 1 or value.size == 0 if size is None else value.shape != (size,)
                if wrong or not np.all(np.isfinite(value)):
                    expected = "(n,), one value per joint" if size is None else f"({size},)"
                    raise ParameterError(f"Push.{name} must be a finite vector of shape {expected}, got {value.shape}")
                object.__setattr__(self, name, value)


@dataclasses.dataclass(frozen=True)
class GoalChange:
    """The goal moves at ``time`` [s]: a new position (3,) [m] and/or quaternion (4,) wxyz."""

    time: float
    position: Any | None = None
    quaternion: Any | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", finite_float(self.time, "GoalChange.time"))
        if self.position is None and self.quaternion is None:
            raise ParameterError("a GoalChange needs a position (3,) and/or a quaternion (4,)")
        if self.position is not None:
            position = float_array(self.position, "GoalChange.position")
            if position.shape != (3,) or not np.all(np.isfinite(position)):
                raise ParameterError(f"GoalChange.position must be a finite vector of shape (3,), got {position.shape}")
            object.__setattr__(self, "position", position)
        if self.quaternion is not None:
            object.__setattr__(self, "quaternion", quat.check_unit(self.quaternion, "GoalChange.quaternion"))


@dataclasses.dataclass(frozen=True, eq=False)
class PlaybackReport:
    """Everything a playback did, tick by tick (all arrays read-only).

    Row i describes tick i: the state at its start (after any event applied at that tick) and
    the command computed from it; ``q[i + 1] = q[i] + dt * qdot[i]`` between events.

    Attributes:
        arm, frame: which arm (:attr:`robots.arm.Arm.name`: ``baxter_right``, ``panda``, ...) and
            frame were controlled.
        dt: control period [s].
        t: shape (n,) [s].
        q: shape (n, d) [rad], d joints.
        qdot: shape (n, d) [rad/s], the commanded joint velocities.
        position: shape (n, 3) [m], gripper position.
        quaternion: shape (n, 4) wxyz, gripper orientation.
        goal_position: shape (n, 3) [m], the goal in force.
        goal_quaternion: shape (n, 4).
        twist: shape (n, 6), the field's request ``[v; omega]``.
        achieved_twist: shape (n, 6), ``J qdot``.
        sigma_min: shape (n,), smallest singular value of the Jacobian.
        tick_seconds: shape (n,) [s], wall time of each tick (kinematics + field + IK).
        events: what happened when, e.g. ``"t=2.00 s: push 0.100 m"``.
        status: one of :data:`STATUSES`.
        message: a sentence describing the outcome.
        final_position_error: [m] at the last tick.
        final_orientation_error: [rad] at the last tick.
        limits: the joint limits that were enforced.
        outside_certified_region: shape (n,) bool, the ticks at which the gripper was outside
            the certified region of a ``cdsp-sd`` position part (all False for a field
            certified everywhere).
        timed: whether the tick stepped the primitive's rollout (its time law, when it has
            one: :func:`robots.fields.tick_stepper`); False: it evaluated the untimed field.
        push_ticks: the ticks at which a push moved the arm (``q`` jumps there).
    """

    arm: str
    frame: str
    dt: float
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    goal_position: np.ndarray
    goal_quaternion: np.ndarray
    twist: np.ndarray
    achieved_twist: np.ndarray
    sigma_min: np.ndarray
    tick_seconds: np.ndarray
    events: tuple[str, ...]
    status: str
    message: str
    final_position_error: float
    final_orientation_error: float
    limits: JointLimits
    outside_certified_region: np.ndarray
    timed: bool = False
    push_ticks: tuple[int, ...] = ()

    @property
    def converged(self) -> bool:
        """Whether the run ended within tolerance of its goal."""
        return self.status == "converged"

    @property
    def duration(self) -> float:
        """Simulated time covered [s]."""
        return float(self.t[-1] + self.dt) if len(self.t) else 0.0

    @property
    def left_certified_region(self) -> bool:
        """Whether the gripper was outside a ``cdsp-sd`` field's certified region at some tick."""
        return bool(np.any(self.outside_certified_region))

    def limit_violations(self, atol: float = 1e-9) -> list[str]:
        """Joint position or velocity limits broken at any tick (empty when none)."""
        return self.limits.violations(self.q, self.qdot, atol=atol)

    def position_errors(self) -> np.ndarray:
        """Distance to the goal in force at each tick, shape (n,) [m]."""
        return np.linalg.norm(self.position - self.goal_position, axis=1)

    def orientation_errors(self) -> np.ndarray:
        """Rotation angle to the goal orientation at each tick, shape (n,) [rad]."""
        return np.asarray(quat.distance(self.quaternion, self.goal_quaternion))

    def summary(self) -> str:
        """One line: status, duration, final errors, median tick time."""
        return (
            f"{self.status} after {self.duration:.2f} s ({len(self.t)} ticks): "
            f"final error {1e3 * self.final_position_error:.2f} mm, {self.final_orientation_error:.4f} rad; "
            f"median tick {1e6 * float(np.median(self.tick_seconds)):.0f} us"
        )


def resolve_gripper_push(arm: Arm, q: np.ndarray, displacement: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Joint angles that move the gripper by ``displacement`` (3,) [m] from ``q``, within the limits.

    Gauss-Newton on the position rows (least-norm joint change each iteration), clipped to
    the position limits; stops when within 0.1 mm. The result may fall short of the request
    near the workspace boundary: compare the gripper positions to see what was achieved.
    """
    lower, upper = arm.limits.lower, arm.limits.upper
    start, _, _ = arm.pose_and_jacobian(q)
    target = start + displacement
    out = q.copy()
    for _ in range(iterations):
        position, _, jacobian = arm.pose_and_jacobian(out)
        error = target - position
        if np.linalg.norm(error) < 1e-4:
            break
        out = np.clip(out + np.linalg.lstsq(jacobian[:3], error, rcond=1e-6)[0], lower, upper)
    return out


def _capital(text: str) -> str:
    return text[:1].upper() + text[1:]


def _outcome_message(arm: Arm, status: str, pos_err: float, ori_err: float, at_bound: np.ndarray, q: np.ndarray, sigma: float) -> str:
    where = f"{1e3 * pos_err:.1f} mm and {ori_err:.3f} rad from the goal"
    if status == "converged":
        return f"the {arm.frame_name} of {arm.title} reached the goal ({where})"
    limits = arm.limits
    near = [
        f"{name} ({'lower' if q[j] - limits.lower[j] < limits.upper[j] - q[j] else 'upper'} limit)"
        for j, name in enumerate(limits.names)
        if at_bound[j] and min(q[j] - limits.lower[j], limits.upper[j] - q[j]) < 0.05
    ]
    joints = f"; joints at their limits: {', '.join(near)}" if near else ""
    if status == "singular":
        return (f"{_capital(arm.title)} stalled at a singular posture (smallest singular value of the Jacobian "
                f"{sigma:.4f}), {where}{joints}")  # fmt: skip
    if status == "unreachable":
        return f"the {arm.frame_name} of {arm.title} stalled {where}{joints}: the goal is probably out of reach"
    return f"the {arm.frame_name} of {arm.title} did not reach the goal within the time allowed ({where}){joints}"


def play(
    arm: Arm,
    field: TaskSpaceField,
    q0: Any | None = None,
    *,
    dt: float = 0.01,
    duration: float = 30.0,
    events: Sequence[Push | GoalChange] = (),
    ik: DifferentialIK | None = None,
    position_tol: float = 1e-3,
    orientation_tol: float = 5e-3,
    stop_when_converged: bool = True,
    stall_speed: float = 1e-3,
    stall_time: float = 1.0,
    timed: bool = True,
    on_tick: Callable[[float, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
) -> PlaybackReport:
    """Play ``field`` on ``arm`` in closed loop from ``q0`` (see the module docstring).

    Args:
        arm: the arm model.
        field: a :class:`robots.fields.TaskSpaceField` in metres (e.g. cdsp's ``PosePrimitive``).
        q0: shape (n,) [rad], within the limits; default the arm's neutral posture.
        dt: control period [s] (0.01 = 100 Hz).
        duration: the longest simulated time [s].
        events: pushes and goal changes, applied at the first tick at or after their time.
        ik: the IK (its ``dt`` must equal ``dt``); default ``DifferentialIK(arm, dt=dt)``.
        position_tol: [m] and
        orientation_tol: [rad]: the run is converged when both errors are within these.
        stop_when_converged: end at convergence after the last event (else run to ``duration``).
        stall_speed: [m/s, rad/s] below which the gripper counts as stopped.
        stall_time: [s] blocked away from the goal (the field asks for more than twice
            ``stall_speed``, the arm produces less than half of it and moves slower than
            ``stall_speed``) before the run ends as unreachable or singular.
        timed: step the primitive's rollout in the tick (its time law and coupling, the
            rollout's clock; see the module docstring), when the field has a stepper
            (:func:`robots.fields.tick_stepper`). False: evaluate the untimed field
            ``field.twist(p, q)`` at each tick (what ``--untimed-field`` plays).
        on_tick: called at every tick with ``(t [s], q (n,), goal_position (3,), goal_quaternion (4,))``,
            while the run goes on (the live view streams it: :mod:`robots.live_view`).

    Returns:
        The :class:`PlaybackReport`.

    Raises:
        ParameterError: ``arm`` is not an :class:`robots.arm.Arm`, ``field`` is not a task-space
            field (a 2-D or 3-D position primitive alone: the message says how to wrap it),
            bad ``q0``, ``dt``, ``duration``, events, or an ``ik`` with another dt.

    Warns:
        RegionWarning: the gripper was outside the certified region of a ``cdsp-sd``
            position part at some tick: the certificate does not cover that part of the run.
    """
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be a robots.arm.Arm (e.g. robots.baxter.BaxterArm), got a {type(arm).__name__}")
    if not isinstance(field, TaskSpaceField):
        raise ParameterError(not_a_task_space_field(field))
    dt, duration = finite_float(dt, "dt"), finite_float(duration, "duration")
    if not (dt > 0 and duration > 0):
        raise ParameterError(f"dt and duration must be positive numbers of seconds, got {dt}, {duration}")
    ik = DifferentialIK(arm, dt=dt) if ik is None else ik
    if abs(ik.dt - dt) > 1e-12:
        raise ParameterError(f"the IK was built for dt={ik.dt} s but the playback runs at dt={dt} s")
    q = arm.neutral.copy() if q0 is None else arm.check_configuration(q0, "q0")
    for event in events:
        if not isinstance(event, Push | GoalChange):
            raise ParameterError(f"events must be Push or GoalChange objects, got {type(event).__name__}")
        if not (np.isfinite(event.time) and event.time >= 0):
            raise ParameterError(f"event times must be >= 0 s, got {event.time}")
        if isinstance(event, Push) and event.joint_displacement is not None and event.joint_displacement.size != arm.n_joints:
            raise ParameterError(f"a Push's joint_displacement needs {arm.n_joints} values for {arm.title}, "
                                 f"got {event.joint_displacement.size}")
    pending = sorted(events, key=lambda e: e.time)
    last_event_time = pending[-1].time if pending else -np.inf
    n_max = int(np.ceil(duration / dt))

    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("q", "qdot", "p", "quat", "gp", "gq", "twist", "achieved")}
    sigmas, ticks, log = [], [], []
    goal_p, goal_q = field.goal_position, field.goal_quaternion
    status, stalled_since = "timeout", None
    segments = [(0, field)]  # (first tick, field in force): a goal change moves a cdsp-sd region
    event_ticks: list[int] = []  # the tick of each entry of log
    push_ticks: list[int] = []
    # The primitive's rollout from the start pose, one step per tick (None: the untimed field).
    stepper = tick_stepper(field, *arm.forward_kinematics(q), dt) if timed else None
    # A field whose tick is compiled (robots.compiled_tick.CompiledTick): C calls instead of steps 1 and 3 (and 2, untimed).
    compiled = field.control_tick(arm, ik, stepper) if hasattr(field, "control_tick") else None
    step = None
    pos_err = ori_err = np.inf
    for i in range(n_max):
        t = i * dt
        while pending and pending[0].time <= t + 1e-12:
            event = pending.pop(0)
            event_ticks.append(i)
            if isinstance(event, Push):
                before, _ = arm.forward_kinematics(q)
                if event.joint_displacement is not None:
                    q = np.clip(q + event.joint_displacement, arm.limits.lower, arm.limits.upper)
                else:
                    q = resolve_gripper_push(arm, q, event.gripper_displacement)
                after, turned = arm.forward_kinematics(q)
                push_ticks.append(i)
                if stepper is not None:  # the rollout goes on from the pushed pose
                    stepper.push(after, turned)
                log.append(f"t={t:.2f} s: push, gripper moved {np.linalg.norm(after - before):.3f} m")
            else:
                field = field.with_goal(position=event.position, quaternion=event.quaternion)
                goal_p, goal_q = field.goal_position, field.goal_quaternion
                compiled = None if compiled is None else field.control_tick(arm, ik, stepper)
                if stepper is not None:  # the parts whose goal moved restart, as in a rollout
                    stepper.change_goal(*arm.forward_kinematics(q), goal_position=event.position,
                                        goal_quaternion=event.quaternion)  # fmt: skip
                segments.append((i, field))
                log.append(f"t={t:.2f} s: goal moved to {np.round(goal_p, 3).tolist()} m")
        start = time.perf_counter()
        if compiled is not None:
            position, orientation, twist, step = compiled(q)
        else:
            position, orientation, jacobian = arm.pose_and_jacobian(q)
            v, omega = field.twist(position, orientation) if stepper is None else stepper.twist(position, orientation)
            twist = np.concatenate([v, omega])
            step = ik.step(q, twist, jacobian)
        ticks.append(time.perf_counter() - start)

        for key, value in (("q", q), ("qdot", step.qdot), ("p", position), ("quat", orientation), ("gp", goal_p),
                           ("gq", goal_q), ("twist", twist), ("achieved", step.achieved)):  # fmt: skip
            rows[key].append(value)
        sigmas.append(step.sigma_min)
        if on_tick is not None:
            on_tick(t, q, goal_p, goal_q)

        pos_err = float(np.linalg.norm(position - goal_p))
        ori_err = float(quat.distance(orientation, goal_q))
        settled = t > last_event_time
        if pos_err <= position_tol and ori_err <= orientation_tol and settled:
            status = "converged"
            if stop_when_converged:
                break
        elif settled:
            status = "timeout"
            # Blocked: the field asks for motion, the arm delivers less than half of it and barely moves.
            # (A field that is merely slow near its goal is not blocked: it gets what it asks.)
            request = float(twist @ twist)
            delivered = float(step.achieved @ twist) / request if request > 0 else 1.0
            speed = max(float(np.linalg.norm(step.achieved[:3])), float(np.linalg.norm(step.achieved[3:])))
            asked = max(float(np.linalg.norm(twist[:3])), float(np.linalg.norm(twist[3:])))
            blocked = delivered < 0.5 and speed < stall_speed and asked > 2.0 * stall_speed
            stalled_since = None if not blocked else (t if stalled_since is None else stalled_since)
            if stalled_since is not None and t - stalled_since >= stall_time:
                status = "singular" if step.sigma_min < SINGULAR_SIGMA else "unreachable"
                break
        q = q + dt * step.qdot

    def stack(key: str, width: int) -> np.ndarray:
        out = np.array(rows[key], dtype=np.float64).reshape(-1, width)
        out.setflags(write=False)
        return out

    def vector(values: list[float]) -> np.ndarray:
        out = np.array(values, dtype=np.float64)
        out.setflags(write=False)
        return out

    q_last = rows["q"][-1]
    message = _outcome_message(arm, status, pos_err, ori_err, step.at_bound, q_last, step.sigma_min)
    positions = stack("p", 3)
    outside = _outside_certified_region(segments, positions)
    if np.any(outside):
        first = int(np.flatnonzero(outside)[0])
        happened = [entry for entry, tick in zip(log, event_ticks, strict=True) if tick <= first]
        when = "starts" if first == 0 else f"left it at t={first * dt:.2f} s" + (f" ({happened[-1]})" if happened else "")
        warnings.warn(
            f"the gripper is outside the certified region of the cdsp-sd position primitive: it {when}, at "
            f"{np.round(positions[first], 3).tolist()} m; the contraction certificate does not hold there "
            f"({int(outside.sum())} of {len(outside)} ticks outside)",
            RegionWarning,
            stacklevel=2,
        )
    outside.setflags(write=False)
    return PlaybackReport(
        arm=arm.name, frame=arm.frame_name, dt=float(dt),
        t=vector([k * dt for k in range(len(ticks))]),
        q=stack("q", arm.n_joints), qdot=stack("qdot", arm.n_joints), position=positions, quaternion=stack("quat", 4),
        goal_position=stack("gp", 3), goal_quaternion=stack("gq", 4), twist=stack("twist", 6),
        achieved_twist=stack("achieved", 6), sigma_min=vector(sigmas), tick_seconds=vector(ticks),
        events=tuple(log), status=status, message=message,
        final_position_error=pos_err, final_orientation_error=ori_err, limits=arm.limits,
        outside_certified_region=outside, timed=stepper is not None, push_ticks=tuple(push_ticks),
    )  # fmt: skip


def _outside_certified_region(segments: list[tuple[int, Any]], positions: np.ndarray) -> np.ndarray:
    """Per tick, whether the gripper was outside the certified region of the field in force then."""
    outside = np.zeros(len(positions), dtype=bool)
    bounds = [first for first, _ in segments[1:]] + [len(positions)]
    for (first, field), end in zip(segments, bounds, strict=True):
        inside = certified_region_mask(field, positions[first:end]) if end > first else None
        if inside is not None:
            outside[first:end] = ~inside
    return outside


def reach(
    arm: Arm,
    position: Any,
    quaternion: Any,
    q0: Any | None = None,
    *,
    dt: float = 0.01,
    duration: float = 20.0,
    position_tol: float = 1e-4,
    orientation_tol: float = 1e-3,
) -> PlaybackReport:
    """Move the gripper to a pose with a :class:`robots.fields.PointAttractor` (closed loop, limits kept).

    The joint angles at the pose are ``report.q[-1]`` when ``report.converged``; otherwise
    ``report.message`` says why the pose was not reached (out of reach, a singularity).
    """
    field = PointAttractor(position, quaternion)
    return play(arm, field, q0, dt=dt, duration=duration, position_tol=position_tol, orientation_tol=orientation_tol)
