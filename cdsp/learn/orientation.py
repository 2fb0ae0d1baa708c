"""Learning an orientation primitive from pose demonstrations (:func:`fit_orientation`).

The orientation part of each demonstration becomes a 3-D demonstration of the rotation vector
``e = 2 log(conj(q*) q)`` with goal 0, learned by :func:`cdsp.fit` like a position.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp._keywords import check_keywords, keyword_names
from cdsp.data.demonstration import Demonstration, orientation_alignment_problem
from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import DemonstrationError, ParameterError
from cdsp.learn.fitting import fit
from cdsp.learn.time_law import fit_time_law, wants_time_law
from cdsp.methods import NAMES
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.spaces import quaternion as quat

#: Default candidate numbers of components for orientation (and pose) fits. Recorded pose
#: tasks come with few demonstrations of a 3-D motion; on the robottasks recordings (protocol
#: holdout) K in (3, 4, 5) gave lower errors than the position default (6, 8, 10) in both parts
#: (orientation 0.20 vs 0.25 rad, position SEA 130 vs 209 cm^2) at a third of the fit time.
#: Chosen on those recordings themselves: pass n_components to override.
POSE_COMPONENTS = (3, 4, 5)


#: A demonstration turning less than this [rad] in total counts as holding its orientation.
STILL_ANGLE = 1e-3


def tangent_demonstrations(demos: Sequence[PoseDemonstration], goals: np.ndarray) -> list[Demonstration]:
    """The orientation part of pose demonstrations as 3-D demonstrations of ``e`` with goal 0.

    Args:
        demos: pose demonstrations.
        goals: shape (4,) (one goal for all) or (len(demos), 4): the orientation each
            demonstration is expressed relative to, ``e = 2 log(conj(goal) q)``.

    ``e`` is computed along each sign-continuous motion without wrapping at the half-turn
    (the angle may exceed pi), so a motion that turns through more than pi from the goal
    stays a continuous curve.
    """
    goals = np.broadcast_to(np.asarray(goals, dtype=np.float64), (len(demos), 4))
    out = []
    for i, (demo, goal) in enumerate(zip(demos, goals)):
        relative = quat.make_continuous(quat.multiply(quat.conjugate(goal), demo.quaternion))
        if relative[-1, 0] < 0:
            relative = -relative
        u = relative[:, 1:]
        s = np.linalg.norm(u, axis=1)
        angle = 2.0 * np.arctan2(s, relative[:, 0])
        scale = np.where(s < 1e-12, 2.0 / np.maximum(relative[:, 0], 1e-12), angle / np.maximum(s, 1e-300))
        e = scale[:, None] * u
        try:
            out.append(Demonstration.from_positions(demo.t, e, goal=np.zeros(3), label=demo.label or f"demonstration {i}"))
        except DemonstrationError as exc:
            raise DemonstrationError(f"orientation of {exc}", index=i) from None
    return out


def holds_orientation(demos: Sequence[PoseDemonstration], goals: np.ndarray) -> bool:
    """True when no demonstration turns more than :data:`STILL_ANGLE` away from its goal."""
    goals = np.broadcast_to(goals, (len(demos), 4))
    return all(np.max(quat.distance(d.quaternion, g[None, :])) < STILL_ANGLE for d, g in zip(demos, goals))


def fit_orientation(
    demos: Sequence[PoseDemonstration] | PoseDemonstration,
    *,
    align_goals: bool = False,
    angle_tol: float = 1e-6,
    max_goal_angle: float | None = None,
    timing: bool | None = None,
    verbose: bool = False,
    **fit_options: Any,
) -> OrientationPrimitive:
    """Learn an orientation primitive from pose demonstrations that end at one orientation.

    Args:
        demos: pose demonstrations (their positions are ignored here).
        align_goals: accept demonstrations that end at different orientations: each is
            learned relative to its own final orientation (the same as rotating it, in the
            world frame, onto the mean final orientation, which becomes the model's goal),
            provided they spread by at most ``max_goal_angle`` from the mean
            (:func:`cdsp.data.demonstration.orientation_alignment_problem`, the rule of
            ``cdsp fit --align-goals`` too); the spread is recorded in the info (``goal_spread_rad``).
        angle_tol: accepted spread of the final orientations [rad] without ``align_goals``.
        max_goal_angle: largest spread ``align_goals`` accepts [rad]; default 0.35 (20 deg);
            ``float("inf")`` for any.
        timing: learn the demonstrations' time law for rollouts
            (:mod:`cdsp.timing.time_law`); None (default) does for the constant-metric methods
            (``cdsp``, ``seds``) and not for the others; True with another method is an error.
        verbose: print the solver's output.
        **fit_options: passed to :func:`cdsp.fit` (method, n_components — default
            :data:`POSE_COMPONENTS` —, gamma, seed, ...).

    Returns:
        The primitive; its field passed :func:`cdsp.fit`'s contraction check.

    Raises:
        DemonstrationError: bad demonstrations, different final orientations, or
            demonstrations that hold one orientation (use :func:`hold_orientation`).
        CertificateError, SolverError: as :func:`cdsp.fit`.
    """
    check_keywords("fit_orientation", fit_options, keyword_names(fit_orientation, exclude=("demos",)) + forwarded_fit_keywords())
    demos = [demos] if isinstance(demos, PoseDemonstration) else list(demos)
    goal, goals = common_orientation(demos, align_goals, angle_tol, max_goal_angle)
    if holds_orientation(demos, goals):
        raise DemonstrationError(
            f"the demonstrations hold one orientation (every sample within {STILL_ANGLE:g} rad of the goal): "
            "there is no orientation motion to learn; use cdsp.primitives.orientation.hold_orientation(goal) instead"
        )
    check_tangent_method(fit_options.get("method", "cdsp"))
    fit_options.setdefault("n_components", POSE_COMPONENTS)
    timed = wants_time_law(timing, fit_options.get("method", "cdsp"))
    tangent = tangent_demonstrations(demos, goals)
    field = fit(tangent, verbose=verbose, **fit_options)
    law = fit_time_law(field, [d.x for d in tangent], [d.t for d in tangent]) if timed else None
    spread = float(np.max(quat.distance(goals, goal[None, :])))
    info = {
        "n_demonstrations": len(demos),
        "n_samples": int(sum(d.n_samples for d in demos)),
        "goal_spread_rad": spread,
        "aligned_goals": bool(align_goals),
    }
    return OrientationPrimitive(field, goal, info, law)


def common_orientation(
    demos: list[PoseDemonstration], align: bool, angle_tol: float, max_goal_angle: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The model's goal orientation and the one each demonstration is learned relative to.

    Returns:
        ``(goal (4,), goals (n, 4))``: without ``align`` every demonstration's final
        orientation must be within ``angle_tol`` of the first one's (then ``goals`` repeats
        ``goal``); with ``align`` ``goal`` is the mean final orientation and ``goals`` the
        demonstrations' own, which must be within ``max_goal_angle`` of it
        (:func:`cdsp.data.demonstration.orientation_alignment_problem`).
    """
    if not demos:
        raise DemonstrationError("expected at least one pose demonstration, got none")
    for i, demo in enumerate(demos):
        if not isinstance(demo, PoseDemonstration):
            raise DemonstrationError(f"demonstration {i}: expected a PoseDemonstration, got {type(demo).__name__}", index=i)
    finals = np.stack([d.goal_quaternion for d in demos])
    if align:
        mean = quat.mean_quaternion(finals)
        spread = np.asarray(quat.distance(finals, mean[None, :]), dtype=float).reshape(-1)
        worst = int(np.argmax(spread))
        problem = orientation_alignment_problem(float(spread[worst]), max_goal_angle)
        if problem is not None:
            raise DemonstrationError(f"demonstration {worst}: {problem}", index=worst)
        return mean, finals
    if max_goal_angle is not None:
        raise ParameterError("max_goal_angle applies with align_goals=True only")
    angles = quat.distance(finals, finals[0][None, :])
    worst = int(np.argmax(angles))
    if angles[worst] > angle_tol:
        raise DemonstrationError(
            f"demonstrations end at different orientations: demonstration {worst} ends "
            f"{angles[worst]:.3g} rad from demonstration 0 (tolerance {angle_tol:g} rad); "
            "pass align_goals=True to learn each relative to its own final orientation",
            index=worst,
        )
    return finals[0], np.broadcast_to(finals[0], finals.shape)


def check_tangent_method(method: object) -> None:
    """Refuse, before fitting, a method whose models cannot be an orientation field (``cdsp-warp``: positions only).

    Raises:
        ParameterError: naming the methods that can.
    """
    if method == "cdsp-warp":
        usable = ", ".join(name for name in NAMES if name != "cdsp-warp")
        raise ParameterError(f"method 'cdsp-warp' learns position primitives only; orientation and pose fits take {usable}")


def forwarded_fit_keywords() -> tuple[str, ...]:
    """The keywords of :func:`cdsp.fit` that :func:`fit_orientation` and :func:`~cdsp.fit_pose` pass on.

    Not the demonstrations, nor the goal alignment and the output they take themselves.
    """
    return keyword_names(fit, exclude=("demos", "align_goals", "max_goal_spread", "verbose"))
