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
path again from where that reach ends). The playback itself is the final word. The :class:`PlacementReport` says what was chosen, why, and how
many candidates were rejected for which reason; ``units_hint`` when the units look wrong.
"""

from __future__ import annotations

import dataclasses
import functools
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp.cli.play import parse_place  # noqa: F401  (--place, parsed where the command line is built)
from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import ParameterError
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
    """

    placement: Placement
    mode: str
    reachable: bool
    reason: str
    tried: int
    rejected: dict[str, int]
    units_hint: str | None
    min_margin: float

    def lines(self) -> list[str]:
        """The report, a few lines."""
        out = [f"placement ({self.mode}): {self.placement.describe()}  [--place {self.placement.spec()}]",
               f"  why: {self.reason}"]  # fmt: skip
        if self.rejected:
            out.append(f"  rejected {sum(self.rejected.values())} of {self.tried} candidates: "
                       + "; ".join(f"{n} {why}" for why, n in self.rejected.items()))  # fmt: skip
        if self.units_hint:
            out.append(f"  units: {self.units_hint}")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """What a placement is checked on, in recorded units: the goal pose and a path ending there.

    Attributes:
        positions: shape (m, 3), the demonstrated path (start first, goal last).
        quaternions: shape (m, 4).
        span: the largest extent of all the recordings' positions [recorded units].
    """

    positions: np.ndarray
    quaternions: np.ndarray
    span: float

    @classmethod
    def of_demonstrations(cls, demos: Sequence[PoseDemonstration], samples: int = 32) -> Motion:
        """The first demonstration's path, ``samples`` points; span over all of them."""
        first = demos[0]
        index = np.unique(np.linspace(0, len(first.t) - 1, samples).round().astype(int))
        points = np.concatenate([d.position for d in demos])
        return cls(first.position[index], first.quaternion[index], float(np.max(np.ptp(points, axis=0))))

    @classmethod
    def of_primitive(cls, primitive: Any, arm: Arm, samples: int = 32) -> Motion:
        """A pose primitive's rollout from where ``cdsp play`` starts it, in the goal orientation.

        The models keep no demonstration: the span is the extent of the position mixture's
        means (the demonstrated region). The start: for a model whose units read as metres on
        ``arm`` (:func:`guess_units`), ``cdsp play``'s default, 0.1 m from the goal along -y and
        +z; else the far end of the demonstrated region (the mixture mean farthest from the goal).
        """
        goal_p, goal_q = np.asarray(primitive.goal_position), np.asarray(primitive.goal_quaternion)
        part = primitive.position
        means = np.vstack([np.zeros(3), np.asarray(part.mixture.means) * part.length_scale])
        span = float(np.max(np.ptp(means, axis=0)))
        if guess_units(span, arm_reach(arm.name, arm.frame_name))[0] == 1.0:
            start = goal_p + np.array(PLAY_START_OFFSET)
        else:
            start = goal_p + means[int(np.argmax(np.linalg.norm(means, axis=1)))]
        run = primitive.rollout(start, goal_q, 0.05, until_converged=True, max_steps=4000)
        index = np.unique(np.linspace(0, len(run.t) - 1, samples).round().astype(int))
        positions, quaternions = np.array(run.position[index]), np.array(run.quaternion[index])
        positions[-1], quaternions[-1] = goal_p, goal_q
        return cls(positions, quaternions, span)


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

    def _path(self, positions: np.ndarray, quaternions: np.ndarray, x: np.ndarray) -> tuple[str | None, list[np.ndarray]]:
        out = [x]
        for p, q in zip(positions[1:], quaternions[1:], strict=True):
            nxt = self.solve(p, q, x, iterations=40)
            if nxt is None:
                return "path leaves the reachable workspace (or runs into a joint limit)", out
            if np.max(np.abs(nxt - x)) > MAX_JOINT_STEP:
                return "path needs a jump between IK solutions", out
            x = nxt
            out.append(x)
        return None, out

    def check(self, positions: np.ndarray, quaternions: np.ndarray) -> tuple[str | None, float]:
        """None when the goal (from neutral), the start (from neutral) and the path after it are reached; else why.

        First the quick IK (goal, start, path); then the playback's own IK (:func:`robots.playback.reach`,
        closed loop from the neutral posture as the demos and ``cdsp play`` start) on the goal and
        the start, and the path again from where that reach ends.
        """
        at_goal = self.solve(positions[-1], quaternions[-1], self.q0)
        if at_goal is None:
            return "goal pose out of reach", np.nan
        x = self.solve(positions[0], quaternions[0], self.q0)
        if x is None:
            return "start pose out of reach", np.nan
        why, _ = self._path(positions, quaternions, x)
        if why is not None:
            return why, np.nan
        from robots.playback import reach

        goal_run = reach(self.arm, positions[-1], quaternions[-1], self.arm.neutral)
        if not goal_run.converged:
            return "goal pose out of reach of the playback's IK", np.nan
        start_run = reach(self.arm, positions[0], quaternions[0], self.arm.neutral)
        if not start_run.converged:
            return "start pose out of reach of the playback's IK", np.nan
        q_start = start_run.q[-1]
        if np.any(q_start < self.lo) or np.any(q_start > self.hi):
            return "start pose within the joint-limit margin", np.nan
        why, path = self._path(positions, quaternions, q_start)
        if why is not None:
            return why + " (from the playback's start)", np.nan
        stack = np.array([goal_run.q[-1], *path])
        return None, float(np.min(np.minimum(stack - self.limits.lower, self.limits.upper - stack)))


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
        motion: the goal pose and the path (:meth:`Motion.of_demonstrations`).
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

    def verdict(placement: Placement) -> tuple[str | None, float]:
        return checker.check(placement.apply_position(motion.positions), placement.apply_quaternion(motion.quaternions))

    target_q = arm.down_quaternion if goal_quaternion is None else np.asarray(goal_quaternion, dtype=np.float64)

    def aligned(yaw: float) -> np.ndarray:  # the tool change c with Rz q_goal c = target: the recorded goal orientation becomes the arm's
        return quat.multiply(quat.conjugate(quat.multiply(quat.from_rotation_vector([0.0, 0.0, yaw]), motion.quaternions[-1])), target_q)

    if mode == "none" or not isinstance(mode, str):
        if mode == "none":
            placement, name = Placement.identity(), "none"
        else:
            x, y, z, yaw_deg, factor = (float(v) for v in mode)
            yaw = np.radians(yaw_deg)
            placement, name = Placement([x, y, z], yaw, factor / units, units, anchor, aligned(yaw)), "manual"
        why, least = verdict(placement)
        reason = ("as given; " if name == "manual" else "recordings used as they are; ") + (
            f"start, goal and path reachable, every joint >= {least:.2f} rad from its limits" if why is None else f"not reachable: {why}")
        return PlacementReport(placement, name, why is None, reason, 1, {} if why is None else {why: 1}, hint, least)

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
    tried = 0
    first: Placement | None = None
    for scale in scales:
        tools = ("goal orientation aligned", "recorded orientations")
        if units == 1.0 and goal_position is None:  # a model in metres: first as it is (the identity placement)
            tools = tools[::-1]
        for tool_name in tools:
            for where, goal in goals:
                for yaw_deg in YAWS:
                    yaw = np.radians(yaw_deg)
                    tool = quat.IDENTITY.copy() if tool_name == "recorded orientations" else aligned(yaw)
                    placement = Placement(goal, yaw, scale, units, anchor, tool)
                    first = first or placement
                    tried += 1
                    why, least = verdict(placement)
                    if why is None:
                        scaled = "true size" if scale == 1.0 else (
                            f"scaled to the --extent {extent:g} m" if scale == first_scale else f"scaled x{scale:.3g}")
                        reason = (f"first candidate that passes: {tool_name}, {where}, {scaled}; start, goal and the "
                                  f"demonstrated path reachable from the neutral posture, every joint >= {least:.2f} rad "
                                  f"(margin {margin:g}) from its limits")  # fmt: skip
                        return PlacementReport(placement, "auto", True, reason, tried, dict(rejected), hint, least)
                    rejected[why] += 1
    assert first is not None
    reason = (f"no candidate passed ({tried} tried: {len(scales)} scales x 2 orientations x {len(goals)} goal positions x "
              f"{len(YAWS)} turns); kept the first")  # fmt: skip
    return PlacementReport(first, "auto", False, reason, tried, dict(rejected), hint, np.nan)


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
