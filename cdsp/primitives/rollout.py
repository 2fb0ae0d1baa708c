"""The one rollout loop: explicit Euler on a field, with pushes, goal changes and a time law.

Every primitive reproduces through :func:`run`: a :class:`Track` per field (one for a position
or an orientation primitive, one per part of a pose, on one clock). A track integrates its
field in the field's coordinates (:meth:`to_field` of the state space's chart: the state
itself for positions, the tangent at the goal for orientations) and, at each step:

1. applies the events of that step: a push moves the state, a goal change moves the chart
   (the field is translated, not re-planned), and a time law goes on from there
   (:meth:`cdsp.timing.time_law.TimedRun.restart`);
2. stops if ``until_converged`` and every state is within the tolerance of the goal (after the
   last event);
3. takes the step in ``n_sub`` explicit-Euler sub-steps (``n_sub`` from the field's step limit),
   each of ``f`` or, while the time law runs, of its timed step (which counts sub-steps);
4. stops at a divergence (:func:`diverged`), else records the state and the velocity.

Each primitive kind provides two hooks: ``_track`` (check its arguments with its chart and
start a :class:`Track`) and ``_result`` (turn the finished track into its rollout type).

A robot's control tick takes the same steps one at a time through a :class:`Stepper` (a
primitive's ``stepper``): from the measured state, on the track's clock, restarted by a push
or a goal change as a rollout's events restart it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from cdsp.exceptions import ParameterError, RolloutError
from cdsp.timing.time_law import CentredVelocity, TimedRun, TimeLaw

if TYPE_CHECKING:
    from cdsp.primitives.position import PositionPrimitive

#: A certified rollout whose distance to the goal exceeds this many times its reference (the
#: start's distance, the length scale L, the distance after a push or goal change) has diverged.
#: A certified field can take a Euclidean distance up by at most sqrt(cond M) <= 3.2e4 (the
#: metric floor of :mod:`cdsp.certificates.numbers`), and at most 2x more while a coupled time law pulls.
DIVERGENCE_FACTOR = 1e6


class Chart(Protocol):
    """What the loop needs of a state space (:mod:`cdsp.spaces.euclidean`, :mod:`cdsp.spaces.unit_quaternion`)."""

    coordinate_name: str

    def to_field(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray: ...
    def from_field(self, y: np.ndarray, goal: np.ndarray) -> np.ndarray: ...
    def field_goal(self, goal: np.ndarray) -> np.ndarray: ...
    def field_within(self, y: np.ndarray, anchor: np.ndarray, tol: float) -> bool: ...
    def apply_push(self, state: np.ndarray, push: np.ndarray) -> np.ndarray: ...
    def distance(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class Schedule:
    """A rollout's clock, checked: step ``dt`` [s], at most ``steps`` steps, the time law's duration."""

    dt: float
    steps: int
    until_converged: bool
    duration: float | None


def check_schedule(dt: float, n_steps: int | None, until_converged: bool, max_steps: int, duration: float | None) -> Schedule:
    """The rollout arguments every primitive shares.

    Raises:
        ParameterError: a non-positive ``dt`` or ``duration``, a negative ``n_steps``, or neither
            ``n_steps`` nor ``until_converged``.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive number of seconds, got {dt}")
    if n_steps is None and not until_converged:
        raise ParameterError("give n_steps, or until_converged=True")
    steps = int(max_steps if n_steps is None else n_steps)
    if steps < 0:
        raise ParameterError(f"n_steps must be >= 0, got {n_steps}")
    if duration is not None and not (np.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration must be a positive number of seconds, got {duration}")
    return Schedule(float(dt), steps, bool(until_converged), duration)


def checked_events(events: Mapping[int, Any] | None, check: Callable[[Any, str], np.ndarray], name: str) -> dict[int, np.ndarray]:
    """``{step: value}`` with each value checked by ``check(value, "name[step]")``."""
    return {int(step): check(value, f"{name}[{step}]") for step, value in (events or {}).items()}


def centred(field: PositionPrimitive, anchor: np.ndarray) -> CentredVelocity:
    """``f`` on goal-centred coordinates ``z = y - anchor``, for the time law."""
    return lambda z: field.field_velocity(z + anchor, anchor)


class Track:
    """One field integrated by the loop: its coordinates, goal, events, time law and record.

    Args:
        field: the position field (for an orientation: the field on the tangent space).
        chart: the state space's chart.
        starts: checked states, shape (s,) or (p, s) (s: the state's size).
        goal: the goal in force at the start.
        goal_changes, pushes: checked events ``{step: value}``.
        tol: the convergence tolerance (in the chart's distance).
        time_law: the law the rollout follows, or None.
        certified: whether a divergence is an error (certified) or a stop (uncertified).
        schedule: the rollout's clock.
    """

    def __init__(self, *, field: PositionPrimitive, chart: Chart, starts: np.ndarray, goal: np.ndarray,
                 goal_changes: dict[int, np.ndarray], pushes: dict[int, np.ndarray], tol: float,
                 time_law: TimeLaw | None, certified: bool, schedule: Schedule) -> None:  # fmt: skip
        self.field, self.chart, self.tol, self.certified = field, chart, tol, certified
        self.single = starts.ndim == 1
        self.dt = schedule.dt
        self.n_sub = field.substeps(schedule.dt)
        self._changes, self._pushes = goal_changes, pushes
        self._last_event = max((*goal_changes, *pushes), default=-1)
        # Every update makes a new array (never in place), so the record can hold references.
        self.y = np.atleast_2d(chart.to_field(starts, goal))
        self.goal, self.anchor = goal, chart.field_goal(goal)
        self.timed = None if time_law is None else TimedRun(
            time_law, centred(field, self.anchor), field.metric, self.y - self.anchor, schedule.dt / self.n_sub,
            schedule.duration)  # fmt: skip
        self._reference = np.maximum(np.linalg.norm(self.y - self.anchor, axis=1), field.length_scale)
        self.states, self.goals, self.velocities = [self.y], [goal], []

    def advance(self, i: int, until_converged: bool) -> bool:
        """Step ``i``: its events, the convergence test, the step. Whether the track goes on."""
        if i in self._changes or i in self._pushes:
            self._apply_events(i)
        if until_converged and i > self._last_event and self.chart.field_within(self.y, self.anchor, self.tol):
            return False
        velocity, y = self._step(self.y, i)
        self.velocities.append(velocity)
        if diverged(y, self.anchor, self._reference, self.certified, i + 1, self.chart.coordinate_name):
            return False  # an uncertified (gmr) field can diverge: stop, report not converged
        self.y = y
        self.states.append(y)
        self.goals.append(self.goal)
        return True

    def _apply_events(self, i: int) -> None:
        state = self.chart.from_field(self.y, self.goal)
        if i in self._pushes:
            state = self.chart.apply_push(state, self._pushes[i])
        self.restart(i, state, self._changes.get(i))
        self.goals[-1] = self.goal
        self.states[-1] = self.y
        self._reference = np.maximum(self._reference, np.linalg.norm(self.y - self.anchor, axis=1))

    def restart(self, i: int, state: np.ndarray, goal: np.ndarray | None = None) -> None:
        """A push or a goal change at step ``i``: go on from ``state`` (in the state space) towards ``goal``.

        ``goal`` None keeps the goal in force. The time law goes on from there
        (:meth:`cdsp.timing.time_law.TimedRun.restart`: its reference is reset, a coupling ends).
        The one place both the rollout's events and a :class:`Stepper`'s restarts take effect.
        """
        if goal is not None:
            self.goal = goal
            self.anchor = self.chart.field_goal(goal)
        self.y = np.atleast_2d(self.chart.to_field(state, self.goal))
        if self.timed is not None:  # go on with the law from here
            self.timed.restart(i * self.n_sub, self.y - self.anchor)

    def _step(self, y: np.ndarray, i: int, first_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The velocity at ``y`` and the coordinates after step ``i`` (``n_sub`` sub-steps).

        With ``first_only`` only the velocity is wanted: the loop stops after the first sub-step.
        """
        field, anchor, timed, n_sub = self.field, self.anchor, self.timed, self.n_sub
        first = None
        for j in range(i * n_sub, (i + 1) * n_sub):
            v = field.field_velocity(y, anchor)
            if timed is not None and timed.running(j) and np.all(np.isfinite(v)):
                z, v = timed.step(centred(field, anchor), y - anchor, v, j)
                y = z + anchor
            else:
                y = y + (self.dt / n_sub) * v
            if first is None:
                first = v
            if first_only or not np.all(np.isfinite(y)):
                break
        return first, y

    def finish(self) -> None:
        """Record the velocity at the last state (without taking its step) if the loop did not."""
        if len(self.velocities) < len(self.states):
            with np.errstate(over="ignore", invalid="ignore"):  # an uncertified (gmr) field may diverge
                self.velocities.append(self._step(self.states[-1], len(self.states) - 1, first_only=True)[0])

    def converged(self, final_states: np.ndarray) -> bool:
        """Whether every final state (in the state space, shape (p, s)) is finite and within ``tol`` of the goal."""
        return bool(np.all(np.isfinite(self.states[-1])) and np.max(self.chart.distance(final_states, self.goals[-1])) <= self.tol)


class Stepper:
    """One rollout taken a step at a time from states measured outside it: a robot's control tick.

    Each :meth:`advance` is one step of the rollout loop (:meth:`Track.advance` without its
    record): from the state given (the measured one, not the loop's own), the ``n_sub`` Euler
    sub-steps of the field or, while a time law runs, of its timed step, on the clock of the
    track (the law's phase moves one step per call). :meth:`restart` is a push or a goal change
    at the current step, exactly as a rollout applies one (:meth:`Track.restart`). Fed its own
    results, with ``restart`` at the events' steps, it takes the rollout's steps.

    Args:
        track: a track of one start, as a primitive's ``_track`` makes it (its events are not used).

    Raises:
        ParameterError: a track of several starts.
    """

    def __init__(self, track: Track) -> None:
        if not track.single:
            raise ParameterError("a stepper follows one start, got a track of several")
        self._track = track
        self._i = 0
        if track.timed is not None:  # a coupled law's nominal reproduction, before the first tick
            track.timed.prepare()

    @property
    def dt(self) -> float:
        """The step [s]."""
        return self._track.dt

    @property
    def steps(self) -> int:
        """Steps taken so far (the clock: ``steps * dt`` seconds since the start)."""
        return self._i

    @property
    def goal(self) -> np.ndarray:
        """The goal in force (in the state space)."""
        return self._track.goal

    @property
    def timed(self) -> bool:
        """Whether the primitive's steps follow a time law (while it runs)."""
        return self._track.timed is not None

    def advance(self, state: np.ndarray) -> np.ndarray:
        """The state one step later from ``state`` (one state, e.g. (3,) or a quaternion (4,)), unchecked.

        Advances the clock by one step. A non-finite result is returned as it is (the caller decides).
        """
        track = self._track
        return track.chart.from_field(self.advance_field(track.chart.to_field(state, track.goal)), track.goal)

    def advance_field(self, y: np.ndarray) -> np.ndarray:
        """:meth:`advance` in the field's coordinates (the chart's ``to_field`` at the goal in force), (s,) -> (s,).

        For a caller that converts faster than the chart's batched functions (one state per tick).
        """
        _, nxt = self._track._step(np.atleast_2d(y), self._i)
        self._i += 1
        return nxt[0]

    def restart(self, state: np.ndarray, goal: np.ndarray | None = None) -> None:
        """A push (the state moved to ``state``) or a goal change (``goal``) at the current step.

        The time law goes on from ``state`` as in a rollout's event at this step; ``goal`` is
        checked by the caller (the primitive's chart).
        """
        self._track.restart(self._i, state, goal)


def step_schedule(dt: float, duration: float | None) -> Schedule:
    """The schedule of a :class:`Stepper`: step ``dt`` [s], no end of its own (the caller stops), the law's duration.

    Raises:
        ParameterError: a non-positive ``dt`` or ``duration``.
    """
    return check_schedule(dt, None, True, 0, duration)


def run(tracks: Sequence[Track], schedule: Schedule) -> None:
    """Step every track on one clock until it stops (converged, diverged) or the steps run out."""
    active = list(tracks)
    i = 0
    while i < schedule.steps and active:
        active = [track for track in active if track.advance(i, schedule.until_converged)]
        i += 1
    for track in tracks:
        track.finish()


def diverged(x: np.ndarray, goal: np.ndarray, reference: np.ndarray, certified: bool, step: int, name: str) -> bool:
    """Whether states ``x`` (p, d) have diverged: non-finite, or beyond :data:`DIVERGENCE_FACTOR` x ``reference``.

    Raises:
        RolloutError: they have, and the field is certified (an uncertified field's rollout stops).
    """
    # largest coordinate against the reference distance: cheap at every step, no overflow, NaN fails
    if np.all(np.abs(x - goal).max(axis=1) <= DIVERGENCE_FACTOR * reference):
        return False
    if certified:
        with np.errstate(over="ignore", invalid="ignore"):
            distance = np.linalg.norm(x - goal, axis=1)
        start = int(np.argmax(np.where(np.isfinite(distance), distance / reference, np.inf)))
        raise RolloutError(
            f"the rollout diverged at step {step}: |{name} - goal| = {distance[start]:.3g}"
            f"{f' (start {start})' if len(x) > 1 else ''}, more than {DIVERGENCE_FACTOR:g} times its reference "
            f"{reference[start]:.3g} (the start's distance or the length scale); a certified field cannot do "
            "this inside its certificate, so the model or the start is outside what was certified",
            step=step,
        )
    return True
