"""Learning a pose primitive: a position fit and an orientation fit on one clock (:func:`fit_pose`)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp._keywords import check_keywords, keyword_names
from cdsp.data.demonstration import check_common_goal, goal_spread
from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import ParameterError
from cdsp.learn.fitting import fit
from cdsp.learn.orientation import (
    POSE_COMPONENTS,
    check_tangent_method,
    common_orientation,
    fit_orientation,
    forwarded_fit_keywords,
    holds_orientation,
)
from cdsp.learn.time_law import fit_time_law, wants_time_law
from cdsp.primitives.orientation import hold_orientation
from cdsp.primitives.pose import PosePrimitive
from cdsp.spaces import quaternion as quat


def fit_pose(
    demos: Sequence[PoseDemonstration] | PoseDemonstration,
    *,
    align_goals: bool = False,
    angle_tol: float = 1e-6,
    max_goal_spread: float | None = None,
    max_goal_angle: float | None = None,
    hold_rate: float = 2.0,
    timing: bool | None = None,
    verbose: bool = False,
    **fit_options: Any,
) -> PosePrimitive:
    """Learn a pose primitive: :func:`cdsp.fit` on the positions, :func:`fit_orientation` on the orientations.

    Args:
        demos: pose demonstrations on their own clocks, ending at one goal pose.
        align_goals: accept demonstrations whose final poses differ: positions are translated
            onto the mean goal, orientations learned relative to their own final orientation
            (the model's goal orientation is the mean), provided the goals spread by at most
            ``max_goal_spread`` and ``max_goal_angle`` (the rule of :func:`cdsp.fit` and
            ``cdsp fit --align-goals``); the spreads before alignment are recorded in the
            info (``position_goal_spread``, ``position_goal_spread_relative``,
            ``orientation_goal_spread_rad``).
        angle_tol: accepted spread of the final orientations [rad] without ``align_goals``.
        max_goal_spread: largest position goal spread ``align_goals`` accepts [data units];
            default 10 % of the motion's size; ``float("inf")`` for any.
        max_goal_angle: largest orientation goal spread ``align_goals`` accepts [rad];
            default 0.35; ``float("inf")`` for any.
        hold_rate: when the demonstrations keep one orientation, the orientation part is
            :func:`~cdsp.primitives.orientation.hold_orientation` with this rate [1/s].
        timing: learn the demonstrations' time law for both parts (see :mod:`cdsp.timing.time_law`
            and :func:`fit_orientation`; default: for the constant-metric methods). The
            orientation part's law is coupled to its nominal reproduction, the position
            part's is not (``model.position.with_time_law(model.position.time_law.with_coupling())``
            is the coupled position part).
        verbose: print the solvers' output.
        **fit_options: passed to both fits (method, n_components — default
            :data:`~cdsp.primitives.orientation.POSE_COMPONENTS` —, gamma, seed, ...).

    Returns:
        The pose primitive; both parts passed their contraction checks.
    """
    check_keywords("fit_pose", fit_options, keyword_names(fit_pose, exclude=("demos",)) + forwarded_fit_keywords())
    demos = [demos] if isinstance(demos, PoseDemonstration) else list(demos)
    tic = time.perf_counter()
    goal, goals = common_orientation(demos, align_goals, angle_tol, max_goal_angle)
    if max_goal_spread is not None and not align_goals:
        raise ParameterError("max_goal_spread applies with align_goals=True only")
    recorded = [d.position_demonstration() for d in demos]
    positions = check_common_goal(recorded, align=align_goals, max_goal_spread=max_goal_spread)
    position_spread, position_scale, _ = goal_spread(recorded)
    check_tangent_method(fit_options.get("method", "cdsp"))
    fit_options.setdefault("n_components", POSE_COMPONENTS)
    timed = wants_time_law(timing, fit_options.get("method", "cdsp"))
    position = fit(positions, verbose=verbose, **fit_options)
    if timed:
        # Positions uncoupled (TimeLaw.with_coupling() gives the coupled law): on the recorded tasks' held-out
        # starts the field generalises better than a blend of the training reproductions
        # (docs/orientation_timing.md); orientations are coupled.
        law = fit_time_law(position, [d.x - position.goal for d in positions], [d.t for d in positions], coupling=0.0)
        position = position.with_time_law(law)
    if holds_orientation(demos, goals):
        orientation = hold_orientation(goal, hold_rate)
    else:
        # a region (cdsp-sd) is a box of positions: the orientation field lives in radians
        orientation_options = {k: v for k, v in fit_options.items() if k != "region"}
        orientation = fit_orientation(demos, align_goals=align_goals, angle_tol=angle_tol, max_goal_angle=max_goal_angle,
                                      timing=timing, verbose=verbose, **orientation_options)  # fmt: skip
    info = {
        "n_demonstrations": len(demos),
        "n_samples": int(sum(d.n_samples for d in demos)),
        "mean_dt": float(np.mean([d.mean_dt for d in demos])),
        "fit_s": time.perf_counter() - tic,
        "aligned_goals": bool(align_goals),
        "position_goal_spread": position_spread,
        "position_goal_spread_relative": position_spread / position_scale,
        "orientation_goal_spread_rad": float(np.max(quat.distance(goals, goal[None, :]))),
    }
    return PosePrimitive(position, orientation, info)
