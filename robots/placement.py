"""Placement: put recordings (or a model fitted on them) into an arm's reachable workspace.

One function, :func:`place`, used by ``cdsp demo`` (the pose demos' ``--data``) and ``cdsp play``
(``--place auto|none|"x,y,z,yaw,scale"``). A :class:`Placement` is

.. math::
    p' = t + k\\, R_z(\\psi)\\, (p - a), \\qquad q' = R_z(\\psi)\\, q\\, c, \\qquad k = u\\, s

with ``a`` the recordings' goal position (the anchor, in recorded units), ``t`` where it goes
[m, the arm's base frame], ``psi`` a turn about the vertical, ``u`` metres per recorded unit
(1, 0.01 for centimetres, 0.001 for millimetres: guessed from the positions' span against the
arm's reach), ``s`` a scale (1: true size) and ``c`` a body-frame tool change (the recording
robot's gripper frame is not this arm's; it changes no world-frame turn of the motion). The
old demos' one printed number ("scale 0.00562") is ``k``: here it is reported as ``u`` and ``s``.

:func:`place` with ``mode="auto"`` tries candidates in order (scales from the largest, tool
changes, anchor positions, turns of 30 degrees) and keeps the first for which the check
passes: from the neutral posture the arm reaches the goal pose, and the start pose, and then
follows the demonstrated path (32 samples, warm-started from the previous point, no joint
moving more than :data:`MAX_JOINT_STEP` between samples: no jump to another IK solution) to
the goal, every joint at least :data:`JOINT_MARGIN` from its limits. First a damped
least-squares IK on the model (about a millisecond per pose) filters the candidates; the one
that passes it is then checked with the playback's own closed-loop IK
(:func:`robots.playback.reach` from the neutral posture to the goal and to the start, the
path again from where that reach ends).

**The learned primitive's reproductions.** The demonstrated path is not what the robot plays:
the learned primitive's reproduction of it may swing elsewhere (and stall at a joint limit).
Given the primitive (fitted in the recordings' units, :meth:`Motion.of_demonstrations`; a
model, :meth:`Motion.of_primitive`), the check also follows its rollouts
(:class:`Reproducer`, :data:`ROLLOUT_DT`; 32 samples evenly spaced in path length and
turning): the reproduction from the played start (with the demonstrated path: the played run),
then, with :class:`Runs`, its reproductions through the playback's push and goal change
(rolled out per candidate, since they happen in the arm's frame; for at most
:data:`EVENT_CANDIDATES` candidates), and the reproductions from the other demonstrations'
starts (not played: preferred, not required). A candidate whose reproduction leaves the reach
is rejected ("learned reproduction ...") and the search goes on (the report says how many were
re-placed so); when no candidate passes the preferred checks, the first that passes the played
run is kept and the report's ``notes`` say what it does not pass. A position model (2-D: on the
plane of :data:`PLANE_AXES`; 3-D) is placed the same way, its orientation held.

The playback itself is the final word. The :class:`PlacementReport` says what was chosen, why,
and how many candidates were rejected for which reason; ``units_hint`` when the units look wrong.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from cdsp.cli.play import parse_place  # noqa: F401  (--place, parsed where the command line is built)
from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import CdspError, ParameterError, RegionWarning
from cdsp.spaces import quaternion as quat
from robots.arm import Arm
from robots.fields import TaskSpaceField

#: Least distance [rad] every joint keeps from its limits along the checked poses.
JOINT_MARGIN = 0.1
#: Largest joint change [rad] between two checked path points (more: the IK jumped to another solution).
MAX_JOINT_STEP = 0.5
#: Tolerances of the kinematic check: position [m], orientation [rad].
CHECK_TOL = (2e-3, 2e-2)
#: Candidate units: metres per recorded unit, with their names.
UNITS = ((1.0, "m"), (0.01, "cm"), (0.001, "mm"))
#: Turns about the vertical tried by ``auto`` [deg], in order.
YAWS = tuple(range(0, 360, 30))
#: ``cdsp play``'s default start relative to the goal [m] (a model in metres).
PLAY_START_OFFSET = (0.0, -0.1, 0.1)
#: Step [s] of the learned primitive's rollouts that the check follows (the playback ticks at 0.01 s).
ROLLOUT_DT = 0.02
#: Longest such rollout [steps].
ROLLOUT_MAX_STEPS = 3000
#: How many candidates that pass everything else get the push and goal-change runs rolled out and checked.
EVENT_CANDIDATES = 8
#: The plane of a 2-D position model in recorded 3-D coordinates (columns: where its x and y go): data x
#: to -y, data y to +x, as the draw demo's table (``robots.demos.draw.TABLE_AXES``), readable from the robot.
PLANE_AXES = ((0.0, 1.0), (-1.0, 0.0), (0.0, 0.0))
_UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres"}


@dataclasses.dataclass(frozen=True, eq=False)
class Placement:
    """``p' = position + units*scale*Rz(yaw) (p - anchor)``, ``q' = Rz(yaw) q tool`` (module docstring).

    Attributes:
        position: shape (3,) [m], where the anchor goes (the arm's base frame).
        yaw: turn about the vertical [rad].
        scale: factor after the unit conversion (1: true size).
        units: metres per recorded unit.
        anchor: shape (3,) [recorded units], the recordings' goal position.
        tool: shape (4,) wxyz, the body-frame tool change.
    """

    position: np.ndarray
    yaw: float = 0.0
    scale: float = 1.0
    units: float = 1.0
    anchor: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    tool: np.ndarray = dataclasses.field(default_factory=lambda: quat.IDENTITY.copy())

    def __post_init__(self) -> None:
        for name in ("position", "anchor", "tool"):
            object.__setattr__(self, name, np.array(getattr(self, name), dtype=np.float64))
        if not (np.isfinite(self.scale) and self.scale > 0 and np.isfinite(self.units) and self.units > 0):
            raise ParameterError(f"a placement's scale and units must be positive, got {self.scale}, {self.units}")

    @classmethod
    def identity(cls) -> Placement:
        """The recordings as they are (metres, in the arm's base frame): ``--place none``."""
        return cls(np.zeros(3))

    @property
    def factor(self) -> float:
        """Metres per recorded unit, scale included (``units * scale``)."""
        return self.units * self.scale

    @property
    def rotation(self) -> np.ndarray:
        """``Rz(yaw)`` as a unit quaternion wxyz."""
        return quat.from_rotation_vector([0.0, 0.0, self.yaw])

    def apply_position(self, p: Any) -> np.ndarray:
        """Recorded positions (..., 3) -> the arm's base frame [m]."""
        matrix = quat.to_matrix(self.rotation)
        return self.position + self.factor * (np.asarray(p, dtype=np.float64) - self.anchor) @ matrix.T

    def apply_quaternion(self, q: Any) -> np.ndarray:
        """Recorded orientations (..., 4) wxyz -> the arm's base frame."""
        return quat.multiply(quat.multiply(self.rotation, np.asarray(q, dtype=np.float64)), self.tool)

    def apply(self, demos: Sequence[PoseDemonstration]) -> list[PoseDemonstration]:
        """Pose demonstrations moved by this placement (time unchanged)."""
        return [PoseDemonstration.from_arrays(d.t, self.apply_position(d.position), self.apply_quaternion(d.quaternion),
                                              normalize=True, label=d.label) for d in demos]  # fmt: skip

    def invert_position(self, p: Any) -> np.ndarray:
        """Positions (..., 3) [m] in the arm's base frame -> recorded units."""
        matrix = quat.to_matrix(self.rotation)
        return self.anchor + (np.asarray(p, dtype=np.float64) - self.position) @ matrix / self.factor

    def invert_quaternion(self, q: Any) -> np.ndarray:
        """Orientations (..., 4) in the arm's base frame -> recorded."""
        inner = quat.multiply(quat.conjugate(self.rotation), np.asarray(q, dtype=np.float64))
        return quat.multiply(inner, quat.conjugate(self.tool))

    def spec(self) -> str:
        """The ``--place`` value that gives this placement back: ``x,y,z,yaw_deg,metres_per_unit``."""
        x, y, z = self.position
        return f"{x:.4g},{y:.4g},{z:.4g},{np.degrees(self.yaw):.4g},{self.factor:.4g}"

    def describe(self) -> str:
        """One line: goal position, turn, units and scale, tool change."""
        unit = next((name for value, name in UNITS if np.isclose(value, self.units)), f"x{self.units:g}")
        tool = quat.distance(self.tool, quat.IDENTITY) if np.any(self.tool != quat.IDENTITY) else 0.0
        return (f"goal at {np.round(self.position, 3).tolist()} m, turned {np.degrees(self.yaw):.0f} deg about the vertical, "
                f"units {unit} (x{self.units:g}), scale {self.scale:.3g} (x{self.factor:.3g} in all), "
                f"tool turned {np.degrees(tool):.0f} deg")  # fmt: skip


@functools.lru_cache(maxsize=None)
def arm_reach(name: str, frame: str) -> float:
    """How far [m] the arm's frame gets from its first joint (the largest of 2000 random postures)."""
    from robots.arm import load_arm
    from robots.arms import ARM_DESCRIPTIONS

    description = ARM_DESCRIPTIONS[name]
    arm = load_arm(description.robot, description.side, frame=frame)
    import pinocchio as pin

    data = arm.model.createData()
    rng = np.random.default_rng(0)
    best = 0.0
    for _ in range(2000):
        q = rng.uniform(arm.limits.lower, arm.limits.upper)
        pin.framesForwardKinematics(arm.model, data, q)
        best = max(best, float(np.linalg.norm(data.oMf[arm._frame_id].translation - data.oMi[1].translation)))
    return best


def guess_units(span: float, reach: float) -> tuple[float, str, str | None]:
    """Metres per recorded unit for positions spanning ``span`` units on an arm reaching ``reach`` [m].

    The largest of :data:`UNITS` that makes the span at most twice the reach. Returns
    ``(units, name, hint)``; the hint (None for metres) says what was assumed and why.
    """
    value, name = next(((v, n) for v, n in UNITS if span * v <= 2.0 * reach), UNITS[-1])
    if value == 1.0:
        return value, name, None
    return value, name, (f"positions span {span:.4g} units: {_UNIT_NAMES[name]}? the arm reaches ~{reach:.2f} m "
                         f"(read as {name}: x{value:g}; record or fit in metres, e.g. cdsp fit --convert-units {name}:m)")


@dataclasses.dataclass(frozen=True, eq=False)
class PlacementReport:
    """What :func:`place` chose and why.

    Attributes:
        placement: the chosen placement.
        mode: ``auto``, ``none`` or ``manual``.
        reachable: the kinematic check passed for the chosen placement.
        reason: why it was chosen (or why none passed).
        tried: number of candidates checked.
        rejected: reason -> number of rejected candidates.
        units_hint: set when the recordings' units look like cm or mm.
        min_margin: least distance [rad] of a joint from its limits along the checked poses (nan: not reached).
        runs_reachable: the learned primitive's push and goal-change runs were checked and passed
            (True), checked and left the reach (False: ``notes`` says how), or not checked (None).
        notes: what a kept candidate did not pass (the push or goal-change run; the learned
            reproductions from the other demonstrations' starts, which are not played).
    """

    placement: Placement
    mode: str
    reachable: bool
    reason: str
    tried: int
    rejected: dict[str, int]
    units_hint: str | None
    min_margin: float
    runs_reachable: bool | None = None
    notes: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        """The report, a few lines."""
        out = [f"placement ({self.mode}): {self.placement.describe()}  [--place {self.placement.spec()}]",
               f"  why: {self.reason}"]  # fmt: skip
        if self.rejected:
            out.append(f"  rejected {sum(self.rejected.values())} of {self.tried} candidates: "
                       + "; ".join(f"{n} {why}" for why, n in self.rejected.items()))  # fmt: skip
        out.extend(f"  note: {note}" for note in self.notes)
        if self.units_hint:
            out.append(f"  units: {self.units_hint}")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


@dataclasses.dataclass(frozen=True, eq=False)
class PosePath:
    """One pose path the check follows, in recorded units (goal last).

    Attributes:
        kind: what it is, for the report and the rejection counts (``"path"``: the demonstrated
            path; ``"learned reproduction"``, ...).
        positions: shape (m, 3).
        quaternions: shape (m, 4).
        jumps: indices ``i`` where the path jumps from point ``i - 1`` to ``i`` (a push): no
            limit on the joint change there.
        played: it starts where the playback starts (re-checked from the playback's own start).
    """

    kind: str
    positions: np.ndarray
    quaternions: np.ndarray
    jumps: tuple[int, ...] = ()
    played: bool = True

    def placed(self, placement: Placement) -> PosePath:
        """This path in the arm's base frame."""
        return dataclasses.replace(self, positions=placement.apply_position(self.positions),
                                   quaternions=placement.apply_quaternion(self.quaternions))  # fmt: skip


@dataclasses.dataclass(frozen=True, eq=False)
class Runs:
    """The playback's events (in the arm's frame), through which the check rolls the learned primitive out per candidate.

    Attributes:
        event_time: when the push and the goal change happen [s].
        push: shape (3,) [m], the gripper's displacement of the push run (None: no push run).
        new_goal: ``(goal position (3,) [m], goal quaternion (4,)) -> (position or None,
            quaternion or None)``, the goal-change run's new goal from the placed goal (None: no
            goal-change run).
    """

    event_time: float
    push: Any | None = None
    new_goal: Callable[[np.ndarray, np.ndarray], tuple[Any | None, Any | None]] | None = None


class Reproducer:
    """A primitive's rollouts as pose paths in recorded units: what the check follows.

    A pose primitive's own rollout; a 3-D position model's with its orientation held; a 2-D
    position model's on the plane of :data:`PLANE_AXES` (recorded units, the plane through the
    origin), its orientation held. Rollouts step :data:`ROLLOUT_DT` and stop within 1e-3 of the
    model's length scale of the goal (1e-3 rad) or after :data:`ROLLOUT_MAX_STEPS` steps.

    Args:
        primitive: a ``PosePrimitive``, or a 2-D / 3-D position primitive (``PositionPrimitive``,
            ``WarpedPrimitive``).
        held_quaternion: shape (4,), the held orientation of a position model (recorded frame).
    """

    def __init__(self, primitive: Any, held_quaternion: Any | None = None) -> None:
        self.primitive = primitive
        self.pose = hasattr(primitive, "goal_quaternion")
        if self.pose:
            self.length = float(primitive.position.length_scale)
            self.held = None
            self.axes = None
        else:
            if held_quaternion is None:
                raise ParameterError("a position model's placement needs the orientation it holds")
            dim = int(np.size(primitive.goal))
            if dim not in (2, 3):
                raise ParameterError(f"only 2-D and 3-D position models can be placed, got a {dim}-D one")
            self.length = float(primitive.length_scale)
            self.held = quat.check_unit(held_quaternion, "held quaternion")
            self.axes = np.array(PLANE_AXES) if dim == 2 else None

    @property
    def goal(self) -> tuple[np.ndarray, np.ndarray]:
        """The goal pose in recorded units (3-D)."""
        if self.pose:
            return np.asarray(self.primitive.goal_position, dtype=np.float64), np.asarray(self.primitive.goal_quaternion)
        return self.embed(self.primitive.goal), self.held.copy()

    def embed(self, x: Any) -> np.ndarray:
        """Model states (..., d) -> recorded 3-D positions (..., 3)."""
        x = np.asarray(x, dtype=np.float64)
        return x if self.axes is None else x @ self.axes.T

    def project(self, p: Any) -> np.ndarray:
        """Recorded 3-D positions or displacements (..., 3) -> model states (..., d) (a 2-D model: onto its plane)."""
        p = np.asarray(p, dtype=np.float64)
        return p if self.axes is None else p @ self.axes

    def means(self) -> np.ndarray:
        """The position mixture's means relative to the goal [recorded units, 3-D], the goal (0) first."""
        part = self.primitive.position if self.pose else self.primitive
        mixture = getattr(part, "mixture", None)
        if mixture is None:  # a cdsp-warp model: its latent field's mixture
            mixture = part.latent.mixture
        return np.vstack([np.zeros(3), self.embed(np.asarray(mixture.means) * self.length)])

    def rollout(self, position: Any, quaternion: Any, *, pushes: dict[int, np.ndarray] | None = None,
                goal_changes: dict[int, tuple[Any | None, Any | None]] | None = None) -> PosePath:  # fmt: skip
        """The primitive's reproduction from a pose (recorded units), with pushes (displacements) and goal changes by step.

        Raises:
            CdspError: the rollout failed (a diverging field).
        """
        pushes, goal_changes = pushes or {}, goal_changes or {}
        tol = 1e-3 * self.length
        options = {"until_converged": True, "tol": tol, "max_steps": ROLLOUT_MAX_STEPS}
        with warnings.catch_warnings():  # a cdsp-sd model's region: the playback itself warns
            warnings.simplefilter("ignore", RegionWarning)
            if self.pose:
                run = self.primitive.rollout(position, quaternion, ROLLOUT_DT, angle_tol=1e-3,
                                             pushes={k: (d, None) for k, d in pushes.items()},
                                             goal_changes=goal_changes, **options)  # fmt: skip
                positions, quaternions = np.array(run.position), np.array(run.quaternion)
            else:
                run = self.primitive.rollout(self.project(position), ROLLOUT_DT,
                                             pushes={k: self.project(d) for k, d in pushes.items()},
                                             goal_changes={k: self.project(p) for k, (p, _) in goal_changes.items() if p is not None},
                                             **options)  # fmt: skip
                positions = self.embed(run.x)
                quaternions = np.repeat(self.held[None], len(positions), axis=0)
        return PosePath("learned reproduction", positions, quaternions, tuple(sorted(k for k in pushes if 0 < k < len(positions))))


def _resample(path: PosePath, samples: int) -> PosePath:
    """``samples`` points of a rollout, evenly spaced in path length and turning (each normalised), the jumps and the end kept."""
    p, q = path.positions, path.quaternions
    step_p = np.linalg.norm(np.diff(p, axis=0), axis=1)
    step_q = np.asarray(quat.distance(q[1:], q[:-1])) if len(q) > 1 else np.zeros(0)
    for jump in path.jumps:  # a push is no distance travelled
        step_p[jump - 1] = step_q[jump - 1] = 0.0
    progress = np.concatenate([[0.0], np.cumsum(step_p / max(step_p.sum(), 1e-12) + step_q / max(step_q.sum(), 1e-12))])
    targets = np.linspace(0.0, progress[-1], samples)
    index = np.searchsorted(progress, targets).clip(0, len(p) - 1)
    keep = [0, len(p) - 1, *(j - 1 for j in path.jumps), *path.jumps]
    index = np.unique(np.concatenate([index, np.array(keep, dtype=int)]))
    jumps = tuple(int(np.searchsorted(index, j)) for j in path.jumps)
    return dataclasses.replace(path, positions=p[index], quaternions=q[index], jumps=jumps)


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """What a placement is checked on, in recorded units: the goal pose and a path ending there, the learned reproductions.

    Attributes:
        positions: shape (m, 3), the path the playback starts on (start first, goal last): the
            demonstrated path, or a model's reproduction from where ``cdsp play`` starts it.
        quaternions: shape (m, 4).
        span: the largest extent of all the recordings' positions [recorded units].
        name: what ``positions`` is (``"path"``: the demonstrated path).
        reproductions: further paths: the learned primitive's reproductions from the
            demonstrations' starts (:meth:`of_demonstrations` with a primitive).
        reproducer: the learned primitive (rolled out through ``runs`` per candidate), or None.
        runs: the playback's push and goal change, or None.
        held: the orientation is held, not learned (a position model): the only tool change is
            the one that maps it onto the arm's goal orientation.
    """

    positions: np.ndarray
    quaternions: np.ndarray
    span: float
    name: str = "path"
    reproductions: tuple[PosePath, ...] = ()
    reproducer: Reproducer | None = None
    runs: Runs | None = None
    held: bool = False

    @property
    def paths(self) -> tuple[PosePath, ...]:
        """The path the playback starts on, then the reproductions."""
        return (PosePath(self.name, self.positions, self.quaternions), *self.reproductions)

    @classmethod
    def of_demonstrations(cls, demos: Sequence[PoseDemonstration], samples: int = 32, *, primitive: Any | None = None,
                          runs: Runs | None = None) -> Motion:  # fmt: skip
        """The first demonstration's path, ``samples`` points; span over all of them.

        With ``primitive`` (fitted on ``demos``, in their units) the learned primitive's
        reproductions from every demonstration's start are checked too (the first one's is the
        played run), and with ``runs`` its reproductions through the playback's push and goal
        change (rolled out per candidate: they depend on the placement).

        Raises:
            CdspError: a rollout of ``primitive`` failed.
        """
        first = demos[0]
        index = np.unique(np.linspace(0, len(first.t) - 1, samples).round().astype(int))
        points = np.concatenate([d.position for d in demos])
        span = float(np.max(np.ptp(points, axis=0)))
        if primitive is None:
            return cls(first.position[index], first.quaternion[index], span)
        reproducer = Reproducer(primitive)
        reproductions = []
        for i, demo in enumerate(demos):
            path = _resample(reproducer.rollout(demo.start_position, demo.start_quaternion), samples)
            kind = "learned reproduction" if i == 0 else "learned reproduction from another demonstration's start"
            reproductions.append(dataclasses.replace(path, kind=kind, played=i == 0))
        return cls(first.position[index], first.quaternion[index], span, reproductions=tuple(reproductions),
                   reproducer=reproducer, runs=runs)  # fmt: skip

    @classmethod
    def of_primitive(cls, primitive: Any, arm: Arm, samples: int = 32, *, runs: Runs | None = None,
                     held_quaternion: Any | None = None) -> Motion:  # fmt: skip
        """A model's rollout from where ``cdsp play`` starts it (a pose model: in its goal orientation).

        The models keep no demonstration: the span is the extent of the position mixture's
        means (the demonstrated region) or of that rollout, the larger. The start: for a 3-D model whose units read as metres
        on ``arm`` (:func:`guess_units`), ``cdsp play``'s default, 0.1 m from the goal along -y
        and +z; else the far end of the demonstrated region (the mixture mean farthest from the
        goal). A position model (2-D: on the plane of :data:`PLANE_AXES`) holds
        ``held_quaternion``. With ``runs``, the check also rolls the model out through the
        playback's push and goal change.

        Raises:
            ParameterError: a position model without ``held_quaternion``, or not 2-D or 3-D.
            CdspError: the rollout failed.
        """
        reproducer = Reproducer(primitive, held_quaternion)
        goal_p, goal_q = reproducer.goal
        means = reproducer.means()
        span = float(np.max(np.ptp(means, axis=0)))
        metres = guess_units(span, arm_reach(arm.name, arm.frame_name))[0] == 1.0
        if metres and reproducer.axes is None:
            start = goal_p + np.array(PLAY_START_OFFSET)
        else:
            start = goal_p + means[int(np.argmax(np.linalg.norm(means, axis=1)))]
        run = reproducer.rollout(start, goal_q)
        span = max(span, float(np.max(np.ptp(run.positions, axis=0))))  # the reproduction may swing beyond the means
        path = _resample(run, samples)
        positions, quaternions = np.array(path.positions), np.array(path.quaternions)
        positions[-1], quaternions[-1] = goal_p, goal_q
        return cls(positions, quaternions, span, name="learned reproduction", reproducer=reproducer, runs=runs,
                   held=not reproducer.pose)  # fmt: skip

    def event_paths(self, placement: Placement, samples: int = 32) -> list[PosePath]:
        """The learned primitive's reproductions of the push run and the goal-change run under ``placement`` (recorded units).

        Raises:
            CdspError: a rollout failed.
        """
        if self.runs is None or self.reproducer is None:
            return []
        runs, out = self.runs, []
        step = max(1, int(round(runs.event_time / ROLLOUT_DT)))
        start_p, start_q = self.positions[0], self.quaternions[0]
        if runs.push is not None:
            displacement = placement.invert_position(placement.position + np.asarray(runs.push, dtype=np.float64)) - placement.anchor
            path = self.reproducer.rollout(start_p, start_q, pushes={step: displacement})
            out.append(dataclasses.replace(_resample(path, samples), kind="push run's learned reproduction"))
        if runs.new_goal is not None:
            goal_p = placement.apply_position(self.positions[-1])
            goal_q = placement.apply_quaternion(self.quaternions[-1])
            new_p, new_q = runs.new_goal(goal_p, goal_q)
            recorded = (None if new_p is None else placement.invert_position(new_p),
                        None if new_q is None or self.held else placement.invert_quaternion(new_q))  # fmt: skip
            if recorded[0] is None and recorded[1] is None:  # a held orientation's turn only: nothing for the model to roll out
                return out
            path = _resample(self.reproducer.rollout(start_p, start_q, goal_changes={step: recorded}), samples)
            positions, quaternions = np.array(path.positions), np.array(path.quaternions)
            if recorded[0] is not None:
                positions[-1] = recorded[0]
            if recorded[1] is not None:
                quaternions[-1] = recorded[1]
            out.append(PosePath("goal-change run's learned reproduction", positions, quaternions))
        return out


class _Checker:
    """The quick kinematic check (module docstring) of one arm."""

    def __init__(self, arm: Arm, margin: float) -> None:
        self.arm = arm
        limits = arm.limits
        half = (limits.upper - limits.lower) / 2
        m = np.minimum(margin, 0.45 * half)
        self.lo, self.hi = limits.lower + m, limits.upper - m
        self.q0 = np.clip(arm.neutral, self.lo, self.hi)
        self.limits = limits

    def solve(self, p: np.ndarray, q: np.ndarray, start: np.ndarray, iterations: int = 80) -> np.ndarray | None:
        x = start.copy()
        for _ in range(iterations):
            position, quaternion, jacobian = self.arm.pose_and_jacobian(x)
            e_p = p - position
            e_o = quat.to_rotation_vector(quat.multiply(q, quat.conjugate(quaternion)))
            if np.linalg.norm(e_p) < CHECK_TOL[0] and np.linalg.norm(e_o) < CHECK_TOL[1]:
                return x
            error = np.concatenate([np.clip(e_p, -0.1, 0.1), np.clip(e_o, -0.3, 0.3)])
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 1e-4 * np.eye(6), error)
            x = np.clip(x + step, self.lo, self.hi)
        return None

    def _path(self, path: PosePath, x: np.ndarray) -> tuple[str | None, list[np.ndarray]]:
        """Follow ``path`` from joint angles ``x`` at its first point (warm-started IK, no jump between solutions)."""
        out = [x]
        for i, (p, q) in enumerate(zip(path.positions[1:], path.quaternions[1:], strict=True), start=1):
            jump = i in path.jumps
            nxt = self.solve(p, q, x, iterations=80 if jump else 40)
            if nxt is None:
                return f"{path.kind} leaves the reachable workspace (or runs into a joint limit)", out
            if not jump and np.max(np.abs(nxt - x)) > MAX_JOINT_STEP:
                return f"{path.kind} needs a jump between IK solutions", out
            x = nxt
            out.append(x)
        return None, out

    def quick(self, paths: Sequence[PosePath], x_start: np.ndarray | None = None, *, goal: bool = True) -> tuple[str | None, np.ndarray | None, list[np.ndarray]]:
        """The quick IK on ``paths`` (arm frame): the goal (from neutral), each path's start (from neutral) and the path.

        ``x_start``: joint angles at the played start (the played paths start there instead);
        ``goal``: check the first path's goal first (not when ``x_start`` is given).
        Returns ``(why or None, joint angles at the played start, every joint vector visited)``.
        """
        visited: list[np.ndarray] = []
        first = paths[0]
        if goal and x_start is None:
            at_goal = self.solve(first.positions[-1], first.quaternions[-1], self.q0)
            if at_goal is None:
                return "goal pose out of reach", None, visited
            visited.append(at_goal)
        played_start = x_start
        for path in paths:
            x = played_start if path.played and played_start is not None else self.solve(path.positions[0], path.quaternions[0], self.q0)
            if x is None:
                return ("start pose out of reach" if path is first and path.played else f"{path.kind}: start out of reach"), None, visited
            if path.played and played_start is None:
                played_start = x
            why, q_path = self._path(path, x)
            visited.extend(q_path)
            if why is not None:
                return why, None, visited
        return None, played_start, visited

    def closed_loop(self, paths: Sequence[PosePath]) -> tuple[str | None, np.ndarray | None, list[np.ndarray]]:
        """The playback's own IK (:func:`robots.playback.reach`, closed loop from the neutral posture) on the goal and
        the played start, then the played paths again (quick IK) from where that reach ends."""
        from robots.playback import reach

        first = paths[0]
        goal_run = reach(self.arm, first.positions[-1], first.quaternions[-1], self.arm.neutral)
        if not goal_run.converged:
            return "goal pose out of reach of the playback's IK", None, []
        start_run = reach(self.arm, first.positions[0], first.quaternions[0], self.arm.neutral)
        if not start_run.converged:
            return "start pose out of reach of the playback's IK", None, []
        q_start = start_run.q[-1]
        if np.any(q_start < self.lo) or np.any(q_start > self.hi):
            return "start pose within the joint-limit margin", None, []
        visited = [goal_run.q[-1]]
        for path in paths:
            if path.played:
                why, q_path = self._path(path, q_start)
                visited.extend(q_path)
                if why is not None:
                    return why + " (from the playback's start)", None, visited
        return None, q_start, visited

    def margin(self, visited: Sequence[np.ndarray]) -> float:
        stack = np.array(visited)
        return float(np.min(np.minimum(stack - self.limits.lower, self.limits.upper - stack)))


def _learned(why: str) -> bool:
    """A rejection by the learned primitive's reproductions (not by the demonstrated path)."""
    return "learned reproduction" in why


def place(
    arm: Arm,
    motion: Motion,
    mode: str | Sequence[float] = "auto",
    *,
    goal_position: Any | None = None,
    goal_quaternion: Any | None = None,
    extent: float | None = None,
    margin: float = JOINT_MARGIN,
) -> PlacementReport:
    """Choose where ``motion`` (recorded units) goes in ``arm``'s workspace.

    Args:
        arm: the arm.
        motion: the goal pose, the path and the learned reproductions (:meth:`Motion.of_demonstrations`,
            :meth:`Motion.of_primitive`).
        mode: ``"auto"`` (search), ``"none"`` (as recorded: metres, the arm's base frame) or
            ``(x, y, z, yaw_deg, metres_per_unit)`` (:func:`parse_place` of ``--place``; checked, not
            searched; the tool change is the "goal orientation aligned" one: the recorded goal
            orientation becomes ``goal_quaternion``).
        goal_position: where the goal should go [m] (the first anchor candidate; default the
            recorded goal for metres, else the arm's task workspace origin).
        goal_quaternion: the arm's goal orientation: the first tool change maps the recorded
            goal orientation onto it (default: the arm's tool pointing down).
        extent: largest extent of the placed motion [m] (the demos' ``--extent``); default none.
        margin: least distance [rad] from the joint limits.

    Returns:
        the :class:`PlacementReport` (``reachable`` False when no candidate passed: the first
        candidate is then returned, with the reasons).
    """
    checker = _Checker(arm, margin)
    anchor = motion.positions[-1]
    reach = arm_reach(arm.name, arm.frame_name)
    units, unit_name, hint = guess_units(motion.span, reach)
    rejected: Counter[str] = Counter()
    budget = [EVENT_CANDIDATES if motion.runs is not None and motion.reproducer is not None else 0]
    played = [path for path in motion.paths if path.played]
    others = [path for path in motion.paths if not path.played]

    def quick_played(placement: Placement) -> tuple[str | None, list[np.ndarray]]:
        """The played paths, the quick IK: (why or None, visited)."""
        why, _, visited = checker.quick([path.placed(placement) for path in played])
        return why, visited

    def closed_loop(placement: Placement) -> tuple[str | None, np.ndarray | None, list[np.ndarray]]:
        """The played paths from the playback's own IK's start: (why or None, joint angles at the start, visited)."""
        return checker.closed_loop([path.placed(placement) for path in played])

    def other_starts(placement: Placement) -> tuple[str | None, list[np.ndarray]]:
        """The reproductions from the other demonstrations' starts (the quick IK)."""
        if not others:
            return None, []
        why, _, visited = checker.quick([path.placed(placement) for path in others], goal=False)
        return why, visited

    def events(placement: Placement, q_start: np.ndarray) -> tuple[bool, str | None, list[np.ndarray]]:
        """The push and goal-change runs (rolled out for this placement), while the budget lasts: (checked, why, visited)."""
        if budget[0] <= 0:
            return False, None, []
        budget[0] -= 1
        try:
            extra = [path.placed(placement) for path in motion.event_paths(placement)]
        except CdspError as error:
            return True, f"the learned primitive's push or goal-change run failed: {error}", []
        if not extra:
            return True, None, []
        why, _, visited = checker.quick(extra, q_start)
        return True, why, visited

    target_q = arm.down_quaternion if goal_quaternion is None else np.asarray(goal_quaternion, dtype=np.float64)

    def aligned(yaw: float) -> np.ndarray:  # the tool change c with Rz q_goal c = target: the recorded goal orientation becomes the arm's
        return quat.multiply(quat.conjugate(quat.multiply(quat.from_rotation_vector([0.0, 0.0, yaw]), motion.quaternions[-1])), target_q)

    checked = _what_is_checked(motion)
    if mode == "none" or not isinstance(mode, str):
        if mode == "none":
            placement, name = Placement.identity(), "none"
        else:
            x, y, z, yaw_deg, factor = (float(v) for v in mode)
            yaw = np.radians(yaw_deg)
            placement, name = Placement([x, y, z], yaw, factor / units, units, anchor, aligned(yaw)), "manual"
        why, visited = quick_played(placement)
        if why is None:
            why, q_start, more = closed_loop(placement)
            visited += more
        notes, runs = [], None
        if why is None:
            others_why, more = other_starts(placement)
            events_checked, events_why, extra = events(placement, q_start)
            visited += more + extra
            runs = (events_why is None) if events_checked else None
            notes = [f"{w}: that run may stall" for w in (events_why,) if w] + [f"{w} (not played)" for w in (others_why,) if w]
        least = checker.margin(visited) if why is None else np.nan
        reason = ("as given; " if name == "manual" else "recordings used as they are; ") + (
            f"{checked} reachable, every joint >= {least:.2f} rad from its limits" if why is None else f"not reachable: {why}")
        return PlacementReport(placement, name, why is None, reason, 1, {} if why is None else {why: 1}, hint, least,
                               runs_reachable=runs, notes=tuple(notes))  # fmt: skip

    size = motion.span * units
    first_scale = min(1.0, extent / size) if extent is not None and size > 0 else 1.0
    scales = [first_scale, 0.7 * first_scale, 0.5 * first_scale]
    origin = np.asarray(arm.description.workspace.origin, dtype=np.float64)
    if goal_position is not None:
        goals = [("the task's goal", np.asarray(goal_position, dtype=np.float64))]
    elif units == 1.0:
        goals = [("the recorded goal", anchor.copy()), ("the arm's task workspace origin", origin)]
    else:
        goals = [("the arm's task workspace origin", origin)]
    base_name, base = goals[-1]
    goals += [(f"{base_name} moved {d} m", base + np.array(d, dtype=np.float64))
              for d in ((0.1, 0, 0), (-0.1, 0, 0), (0, 0.1, 0), (0, -0.1, 0), (0, 0, 0.1), (0, 0, -0.1))]
    tools = ("goal orientation aligned", "recorded orientations")
    if motion.held:  # a held orientation: only the tool change that puts it on the arm's goal orientation
        tools = tools[:1]
    elif units == 1.0 and goal_position is None:  # a model in metres: first as it is (the identity placement)
        tools = tools[::-1]
    tried = 0
    first: Placement | None = None
    # The first candidate that passed the played paths but not the other starts (its runs passed or were not
    # checked), and the first whose push or goal-change run failed: kept when no candidate passes everything.
    partial: dict[str, tuple[Placement, float, str, bool | None, str]] = {}

    def chosen(placement: Placement, least: float, description: str, runs: bool | None, notes: Sequence[str] = ()) -> PlacementReport:
        learned = sum(n for why, n in rejected.items() if _learned(why))
        again = (f" (re-placed: {learned} candidate{'s' if learned > 1 else ''} reached the demonstrated path but "
                 "not the learned primitive's reproductions)") if learned and motion.name == "path" and not notes else ""  # fmt: skip
        lead = "first candidate that passes" if not notes else "kept the first candidate that passes the played run"
        what = checked if not notes else _what_is_checked(motion, others=False, events=runs is not False)
        reason = (f"{lead}: {description}; {what} reachable from the neutral posture, every "
                  f"joint >= {least:.2f} rad (margin {margin:g}) from its limits{again}")  # fmt: skip
        return PlacementReport(placement, "auto", True, reason, tried, dict(rejected.most_common()), hint, least,
                               runs_reachable=runs, notes=tuple(notes))  # fmt: skip

    def kept() -> PlacementReport:
        if "others" in partial:
            placement, least, description, runs, why = partial["others"]
            return chosen(placement, least, description, runs,
                          [f"no candidate passed the learned reproductions from every demonstration's start; the first that "
                           f"passed the played runs is kept ({why}: not played)"])  # fmt: skip
        placement, least, description, runs, why = partial["events"]
        return chosen(placement, least, description, False,
                      [f"the push or goal-change run leaves the reach for each candidate checked with them (the first: {why}): "
                       "the first is kept; that run may stall"])  # fmt: skip

    for scale in scales:
        for tool_name in tools:
            for where, goal in goals:
                for yaw_deg in YAWS:
                    yaw = np.radians(yaw_deg)
                    tool = quat.IDENTITY.copy() if tool_name == "recorded orientations" else aligned(yaw)
                    placement = Placement(goal, yaw, scale, units, anchor, tool)
                    first = first or placement
                    tried += 1
                    why, visited = quick_played(placement)
                    others_why, more = other_starts(placement) if why is None else (None, [])
                    if why is None and not (others_why is not None and "others" in partial):
                        why, q_start, closed = closed_loop(placement)
                        visited += closed
                    if why is not None or (others_why is not None and "others" in partial):
                        rejected[why or others_why] += 1
                        continue
                    events_checked, events_why, extra = events(placement, q_start)
                    least = checker.margin(visited + more + extra)
                    scaled = "true size" if scale == 1.0 else (
                        f"scaled to the --extent {extent:g} m" if scale == first_scale else f"scaled x{scale:.3g}")
                    description = f"{tool_name}, {where}, {scaled}"
                    if events_why is None and others_why is None:
                        return chosen(placement, least, description, True if events_checked else None)
                    if events_why is not None:
                        rejected[events_why] += 1
                        partial.setdefault("events", (placement, least, description, False, events_why))
                    else:
                        rejected[others_why] += 1
                        partial["others"] = (placement, least, description, True if events_checked else None, others_why)
                    if events_checked and budget[0] == 0:  # no more candidates get their runs checked: keep the best so far
                        return kept()
    assert first is not None
    if partial:
        return kept()
    reason = (f"no candidate passed ({tried} tried: {len(scales)} scales x {len(tools)} orientation{'s' if len(tools) > 1 else ''} x "
              f"{len(goals)} goal positions x {len(YAWS)} turns); kept the first")  # fmt: skip
    return PlacementReport(first, "auto", False, reason, tried, dict(rejected.most_common()), hint, np.nan)


def _what_is_checked(motion: Motion, *, others: bool = True, events: bool = True) -> str:
    """For the report: ``start, goal, the demonstrated path and the learned primitive's reproductions (...)``.

    ``others``/``events``: include the reproductions from the other demonstrations' starts / the push and goal-change runs.
    """
    parts = ["start, goal"]
    parts.append("the demonstrated path" if motion.name == "path" else "the learned primitive's reproduction")
    n = len(motion.reproductions)
    if n and not others:
        parts.append("the learned primitive's reproduction from the played start")
    elif n == 1:
        parts.append("the learned primitive's reproduction from the demonstration's start")
    elif n:
        parts.append(f"the learned primitive's reproductions from the {n} demonstrations' starts")
    runs = motion.runs
    if runs is not None and motion.reproducer is not None and events:
        names = [name for name, given in (("push", runs.push is not None), ("goal-change", runs.new_goal is not None)) if given]
        if names:
            parts.append(f"its {' and '.join(names)} run{'s' if len(names) > 1 else ''}")
    return ", ".join(parts[:-1]) + " and " + parts[-1]


class PlacedField:
    """A pose field in recorded units played in the arm's frame through a :class:`Placement` (``cdsp play --place``).

    ``v' = k R v``, ``omega' = R omega`` (the tool change is body-frame: it turns no angular
    velocity); goals and pushes are mapped back into recorded units.
    """

    def __init__(self, field: TaskSpaceField, placement: Placement) -> None:
        self._field, self._placement = field, placement
        self._matrix = quat.to_matrix(placement.rotation)

    @property
    def field(self) -> TaskSpaceField:
        """The field in recorded units."""
        return self._field

    @property
    def placement(self) -> Placement:
        return self._placement

    @property
    def goal_position(self) -> np.ndarray:
        return self._placement.apply_position(self._field.goal_position)

    @property
    def goal_quaternion(self) -> np.ndarray:
        return self._placement.apply_quaternion(self._field.goal_quaternion)

    def _out(self, v: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._placement.factor * self._matrix @ np.asarray(v), self._matrix @ np.asarray(omega)

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pl = self._placement
        return self._out(*self._field.twist(pl.invert_position(position), pl.invert_quaternion(quaternion)))

    def with_goal(self, position: Any | None = None, quaternion: Any | None = None) -> PlacedField:
        pl = self._placement
        moved = self._field.with_goal(None if position is None else pl.invert_position(position),
                                      None if quaternion is None else pl.invert_quaternion(quaternion))  # fmt: skip
        return PlacedField(moved, pl)

    def stepper(self, position: Any, quaternion: Any, dt: float) -> PlacedStepper | None:
        make = getattr(self._field, "stepper", None)
        if make is None:
            return None
        pl = self._placement
        return PlacedStepper(make(pl.invert_position(position), pl.invert_quaternion(quaternion), dt), self)


class PlacedStepper:
    """A :class:`PlacedField`'s tick: the inner field's rollout step in recorded units, mapped."""

    def __init__(self, inner: Any, field: PlacedField) -> None:
        self._inner, self._field = inner, field

    def twist(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pl = self._field.placement
        return self._field._out(*self._inner.twist(pl.invert_position(position), pl.invert_quaternion(quaternion)))

    def push(self, position: Any, quaternion: Any) -> None:
        pl = self._field.placement
        self._inner.push(pl.invert_position(position), pl.invert_quaternion(quaternion))

    def change_goal(self, position: Any, quaternion: Any, goal_position: Any | None = None,
                    goal_quaternion: Any | None = None) -> None:  # fmt: skip
        pl = self._field.placement
        self._inner.change_goal(pl.invert_position(position), pl.invert_quaternion(quaternion),
                                None if goal_position is None else pl.invert_position(goal_position),
                                None if goal_quaternion is None else pl.invert_quaternion(goal_quaternion))  # fmt: skip
