"""A recorded motion of a pose: time, position and unit quaternion per sample."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any

import numpy as np

from cdsp.data.demonstration import (
    Demonstration,
    _checked_t_x,
    check_common_goal,
    goal_spread,
    orientation_alignment_problem,
    position_alignment_problem,
)
from cdsp.exceptions import DemonstrationError, QuaternionError
from cdsp.spaces import quaternion as quat
from cdsp.spaces.quaternion import mean_quaternion


@dataclasses.dataclass(frozen=True, eq=False)
class PoseDemonstration:
    """One demonstration of a pose motion (position and orientation on one clock).

    Arrays are copied to float64, validated and made read-only. Quaternions must be unit
    (use :meth:`from_arrays` with ``normalize=True`` to opt in to normalising) and are made
    sign-continuous along the motion, so ``q`` and ``-q`` recorded at neighbouring samples
    do not look like a half-turn.

    Attributes:
        t: Sample times, shape (n,) [s], strictly increasing.
        position: Positions, shape (n, 3) [data units, e.g. m or cm].
        quaternion: Orientations, shape (n, 4), unit, scalar first ``(w, x, y, z)``.
        label: Optional name used in error messages.
    """

    t: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    label: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.label, str):
            raise DemonstrationError(f"expected label to be a str, got {type(self.label).__name__}")
        prefix = f"{self.label}: " if self.label else ""
        t, position = _checked_t_x(self.t, self.position, prefix, name="position", dims=(3,))
        try:
            q = np.asarray(self.quaternion, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DemonstrationError(f"{prefix}quaternion must be numeric: {exc}") from None
        if q.shape != (len(t), 4):
            raise DemonstrationError(
                f"{prefix}expected quaternions of shape ({len(t)}, 4) (w, x, y, z) to match "
                f"position {position.shape}, got {q.shape}"
            )
        try:
            q = quat.check_unit(q, f"{prefix}quaternion")
        except QuaternionError as exc:
            raise DemonstrationError(str(exc)) from None
        q = quat.make_continuous(q)
        for name, array in (("t", t), ("position", position), ("quaternion", q)):
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @classmethod
    def from_arrays(
        cls, t: Any, position: Any, quaternion: Any, *, normalize: bool = False, label: str = ""
    ) -> PoseDemonstration:
        """Build a pose demonstration, optionally normalising the quaternions first.

        Args:
            t: shape (n,) [s].
            position: shape (n, 3).
            quaternion: shape (n, 4), scalar first.
            normalize: divide each quaternion by its norm instead of refusing non-unit ones.
            label: name for error messages.
        """
        if normalize:
            prefix = f"{label}: " if label else ""
            try:
                quaternion = quat.check_unit(quaternion, f"{prefix}quaternion", normalize=True)
            except QuaternionError as exc:
                raise DemonstrationError(str(exc)) from None
        return cls(t=t, position=position, quaternion=quaternion, label=label)

    @property
    def n_samples(self) -> int:
        """Number of samples n."""
        return self.t.shape[0]

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def mean_dt(self) -> float:
        """Mean sampling interval [s]."""
        return self.duration / (self.n_samples - 1)

    @property
    def start_position(self) -> np.ndarray:
        """shape (3,)."""
        return self.position[0]

    @property
    def start_quaternion(self) -> np.ndarray:
        """shape (4,)."""
        return self.quaternion[0]

    @property
    def goal_position(self) -> np.ndarray:
        """The last position, shape (3,)."""
        return self.position[-1]

    @property
    def goal_quaternion(self) -> np.ndarray:
        """The last orientation, shape (4,)."""
        return self.quaternion[-1]

    def position_demonstration(self) -> Demonstration:
        """The position part as a :class:`~cdsp.Demonstration` (velocities by differentiation)."""
        return Demonstration.from_positions(self.t, self.position, label=self.label)

    def tangent_vectors(self, goal: Any | None = None) -> np.ndarray:
        """Orientation errors ``e = 2 log(conj(goal) * q)`` along the motion, shape (n, 3) [rad].

        ``goal`` defaults to the last orientation (then ``e[-1] = 0``).
        """
        goal = self.goal_quaternion if goal is None else quat.check_unit(goal, "goal quaternion")
        return quat.to_rotation_vector(quat.multiply(quat.conjugate(goal), self.quaternion))

    def __repr__(self) -> str:
        label = f"label={self.label!r}, " if self.label else ""
        angle = quat.distance(self.start_quaternion, self.goal_quaternion)
        return (
            f"PoseDemonstration({label}n_samples={self.n_samples}, duration={self.duration:.4g} s, "
            f"start-goal distance {np.linalg.norm(self.goal_position - self.start_position):.4g}, "
            f"start-goal angle {angle:.3g} rad)"
        )


def check_common_goal_pose(
    demos: Iterable[PoseDemonstration],
    *,
    tol: float | None = None,
    angle_tol: float = 1e-6,
    align: bool = False,
    max_goal_spread: float | None = None,
    max_goal_angle: float | None = None,
) -> list[PoseDemonstration]:
    """Check that pose demonstrations end at one goal pose, optionally aligning them onto the mean.

    Args:
        demos: one or more pose demonstrations.
        tol: accepted position spread [data units] (default as :func:`cdsp.check_common_goal`).
        angle_tol: accepted orientation spread [rad]: the largest angle between a
            demonstration's final orientation and the mean final orientation.
        align: translate and rotate each demonstration so that it ends at the mean goal pose,
            instead of refusing a spread above the tolerances. The rotation is applied on the
            left (world frame) and about the goal position. The spreads must be within the
            alignment rule (:func:`cdsp.data.demonstration.position_alignment_problem`,
            :func:`~cdsp.data.demonstration.orientation_alignment_problem`).
        max_goal_spread: largest position spread ``align`` accepts [data units]; default 10 %
            of the motion's size; ``inf`` for any.
        max_goal_angle: largest orientation spread ``align`` accepts [rad]; default 0.35.

    Returns:
        The demonstrations (new aligned objects when ``align`` is true).

    Raises:
        DemonstrationError: no demonstrations, a non-PoseDemonstration element, or a goal
            spread above the tolerance; ``index`` names the worst demonstration.
    """
    demos = list(demos)
    if not demos:
        raise DemonstrationError("expected at least one pose demonstration, got none")
    for i, demo in enumerate(demos):
        if not isinstance(demo, PoseDemonstration):
            raise DemonstrationError(
                f"demonstration {i}: expected a PoseDemonstration, got {type(demo).__name__}", index=i
            )
    mean_q = mean_quaternion(np.stack([d.goal_quaternion for d in demos]))
    angles = np.array([quat.distance(d.goal_quaternion, mean_q) for d in demos])
    if align:
        spread, scale, worst_p = goal_spread([d.position_demonstration() for d in demos])
        worst_a = int(np.argmax(angles))
        for problem, index in ((position_alignment_problem(spread, scale, max_goal_spread), worst_p),
                               (orientation_alignment_problem(float(angles[worst_a]), max_goal_angle), worst_a)):
            if problem is not None:
                raise DemonstrationError(f"demonstration {index}: {problem}", index=index)
        mean_p = np.mean([d.goal_position for d in demos], axis=0)
        aligned = []
        for demo in demos:
            # World-frame rotation taking this demonstration's final orientation to the mean.
            turn = quat.multiply(mean_q, quat.conjugate(demo.goal_quaternion))
            rotation = quat.to_matrix(turn)
            position = (demo.position - demo.goal_position) @ rotation.T + mean_p
            q = quat.multiply(turn, demo.quaternion)
            aligned.append(dataclasses.replace(demo, position=position, quaternion=q))
        return aligned
    worst = int(np.argmax(angles))
    if angles[worst] > angle_tol:
        raise DemonstrationError(
            f"demonstrations end at different orientations: spread {angles[worst]:.3g} rad > "
            f"tolerance {angle_tol:.3g} rad (demonstration {worst}"
            f"{' (' + demos[worst].label + ')' if demos[worst].label else ''}); "
            "pass align=True to rotate them onto the mean goal orientation",
            index=worst,
        )
    check_common_goal([d.position_demonstration() for d in demos], tol=tol)
    return demos
