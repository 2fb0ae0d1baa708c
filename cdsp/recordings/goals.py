"""The goal check across recordings: report how far their final poses spread, align or refuse.

Without alignment the demonstrations must share their goal (to ``1e-6`` of the motion's
scale, as :func:`cdsp.check_common_goal`). With alignment each is moved onto the mean goal
(translated; orientations turned in the world frame onto the mean final orientation) provided
the spread stays within the rule the fits apply too
(:func:`cdsp.data.demonstration.position_alignment_problem`,
:func:`~cdsp.data.demonstration.orientation_alignment_problem`): by default 10 % of the motion's
size (the largest distance of a sample from its goal) and 0.35 rad (20 deg). A larger spread
usually means the recordings are of different tasks or frames, so it is refused unless the
threshold is raised explicitly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from cdsp.data.demonstration import (
    Demonstration,
    check_common_goal,
    orientation_alignment_problem,
    position_alignment_problem,
)
from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import RecordingError
from cdsp.spaces import quaternion as quat
from cdsp.spaces.quaternion import mean_quaternion

_SAME_GOAL_RTOL = 1e-6
_SAME_GOAL_ANGLE = 1e-6


def check_goals(
    demos: Sequence[Demonstration | PoseDemonstration],
    kind: str,
    *,
    align: bool = False,
    max_spread: float | None = None,
    max_angle: float | None = None,
    paths: Sequence[object] | None = None,
    move: bool = True,
) -> tuple[list[Demonstration | PoseDemonstration], list[str]]:
    """Check (and optionally align) the goals of demonstrations of one kind.

    Args:
        demos: position demonstrations (kind ``"position"``) or pose demonstrations.
        kind: ``"position"``, ``"orientation"`` (positions ignored) or ``"pose"``.
        align: move every demonstration onto the mean goal instead of refusing any spread.
        max_spread: largest position spread accepted by alignment [data units]; default
            :data:`~cdsp.data.demonstration.ALIGN_MAX_FRACTION` of the motion's size.
        max_angle: largest orientation spread accepted by alignment [rad]; default
            :data:`~cdsp.data.demonstration.ALIGN_MAX_ANGLE`.
        paths: the demonstrations' files, for the error's ``path``.
        move: with ``align``, move the demonstrations onto the mean goal; False checks the
            spread only and returns them as recorded, for a fit given ``align_goals=True`` to
            align them and record the spread in the model (``cdsp fit --align-goals``).

    Returns:
        ``(demonstrations, report lines)``.

    Raises:
        RecordingError: a spread above the tolerance (no alignment) or above the threshold
            (alignment); ``index`` names the worst demonstration.
    """
    demos = list(demos)
    if kind == "position":
        positions = [d.x for d in demos]
        goals = np.stack([d.goal for d in demos])
    else:
        positions = [d.position for d in demos]
        goals = np.stack([d.goal_position for d in demos])
    scale = max(float(np.linalg.norm(x - g, axis=1).max()) for x, g in zip(positions, goals))
    offsets = np.linalg.norm(goals - goals.mean(axis=0), axis=1)
    worst_p = int(np.argmax(offsets))
    spread = float(offsets[worst_p])
    angles = np.zeros(len(demos))
    if kind != "position":
        finals = np.stack([d.goal_quaternion for d in demos])
        angles = np.asarray(quat.distance(finals, mean_quaternion(finals)), dtype=float).reshape(-1)
    worst_a = int(np.argmax(angles))
    angle = float(angles[worst_a])
    uses_position = kind != "orientation"
    uses_angle = kind != "position"

    parts = []
    if uses_position:
        parts.append(f"position spread {spread:.3g} (worst {demos[worst_p].label or worst_p})")
    if uses_angle:
        parts.append(f"orientation spread {angle:.3g} rad (worst {demos[worst_a].label or worst_a})")
    lines = [", ".join(parts) + f" over {len(demos)} demonstration(s)"]

    def refuse(text: str, index: int) -> RecordingError:
        path = None if paths is None else paths[index]
        return RecordingError(f"{demos[index].label}: {text}", path=path, index=index)

    if not align:
        if uses_position and spread > _SAME_GOAL_RTOL * scale:
            raise refuse(
                f"the demonstrations end at different goals: position spread {spread:.3g} "
                f"(tolerance {_SAME_GOAL_RTOL * scale:.3g}); align the goals to move them onto the mean goal",
                worst_p,
            )
        if uses_angle and angle > _SAME_GOAL_ANGLE:
            raise refuse(
                f"the demonstrations end at different orientations: spread {angle:.3g} rad "
                f"(tolerance {_SAME_GOAL_ANGLE:g} rad); align the goals to rotate them onto the mean",
                worst_a,
            )
        lines.append("common goal")
        return demos, lines

    problem = position_alignment_problem(spread, scale, max_spread) if uses_position else None
    if problem is not None:
        raise refuse(problem, worst_p)
    problem = orientation_alignment_problem(angle, max_angle) if uses_angle else None
    if problem is not None:
        raise refuse(problem, worst_a)
    if not move:
        lines.append("within the alignment limits: the fit aligns them onto the mean goal")
        return demos, lines
    if kind == "position":
        aligned = check_common_goal(demos, align=True, max_goal_spread=float("inf"))  # checked above
        lines.append("aligned onto the mean goal (translated)")
    else:
        aligned = _align_poses(demos)
        lines.append("aligned onto the mean goal pose (positions translated, orientations turned in the world frame)")
    return list(aligned), lines


def _align_poses(demos: list[PoseDemonstration]) -> list[PoseDemonstration]:
    """Translate each motion onto the mean goal position and turn its orientations onto the mean
    final orientation (``q -> turn * q``, world frame); the path of the positions keeps its shape,
    as in :func:`cdsp.learn.pose.fit_pose` with ``align_goals``."""
    mean_p = np.mean([d.goal_position for d in demos], axis=0)
    mean_q = mean_quaternion(np.stack([d.goal_quaternion for d in demos]))
    out = []
    for demo in demos:
        turn = quat.multiply(mean_q, quat.conjugate(demo.goal_quaternion))
        position = demo.position + (mean_p - demo.goal_position)
        out.append(dataclasses.replace(demo, position=position, quaternion=quat.multiply(turn, demo.quaternion)))
    return out
