"""A recorded goal-directed motion, the check that several of them share one goal, and the rule
of goal alignment (how far apart goals may be for ``align_goals`` to move them together)."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from cdsp.exceptions import DemonstrationError, ParameterError

#: Motions whose path length (or start-to-goal distance) is below this fraction of the
#: data's magnitude count as not moving at all.
_ZERO_MOTION_RTOL = 1e-9

#: Default goal tolerance of :func:`check_common_goal`, as a fraction of the data's scale.
_GOAL_RTOL = 1e-6

#: Default largest goal spread alignment accepts, as a fraction of the motion's size (the
#: largest distance of a sample from its demonstration's goal). Goals further apart usually
#: mean recordings of different tasks or in different frames, not one task recorded twice.
ALIGN_MAX_FRACTION = 0.1

#: Default largest spread of the final orientations alignment accepts [rad] (20 deg).
ALIGN_MAX_ANGLE = 0.35

#: Largest accepted miss of the integrated velocities, as a fraction of the motion's extent
#: (see :func:`velocity_mismatch`). Consistent data miss by far less: the 210 LASA
#: demonstrations by at most 0.5 %; velocities that are zero while the positions move miss by
#: 100 %, velocities in the wrong unit or sign by more.
VELOCITY_RTOL = 0.25


def _format_vector(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{value:.4g}" for value in v) + "]"


def _as_float64(name: str, value: Any, prefix: str) -> np.ndarray:
    """Return a float64 copy of ``value`` or raise a DemonstrationError naming ``name``."""
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: a Python int beyond any float
        raise DemonstrationError(f"{prefix}{name} must be numeric: {exc}") from None


#: The largest component a demonstration's positions and goal, or a recording's positions and
#: quaternions, may hold, in any unit (1e12 nm is 1 km). Velocities are not bounded: they scale with
#: the clock (positions in nm sampled every ns are 1e15 nm/s). Larger values are corrupted data: their
#: squares overflow, and a motion's extent computed from them makes its other samples look still
#: ("the motion starts at its goal").
MAX_MAGNITUDE = 1e12
#: How an error names a component beyond MAX_MAGNITUDE (after the value).
BEYOND_MAGNITUDE = f"beyond {MAX_MAGNITUDE:g} in magnitude, which no unit reaches: a corrupted value?"


def first_beyond_magnitude(array: np.ndarray) -> tuple[int, ...] | None:
    """The index of the first component of ``array`` beyond :data:`MAX_MAGNITUDE` in magnitude, or None."""
    huge = np.argwhere(np.abs(array) > MAX_MAGNITUDE)
    return tuple(int(i) for i in huge[0]) if huge.size else None


def _check_finite(name: str, array: np.ndarray, prefix: str, unit: str = "sample", bounded: bool = True) -> None:
    """Raise if ``array`` holds NaN or inf (or, if ``bounded``, beyond MAX_MAGNITUDE), naming the first bad sample (row)."""
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        where = tuple(bad[0])
        kind = "NaN" if np.isnan(array[where]) else "inf"
        raise DemonstrationError(f"{prefix}{name} contains {kind} at {unit} {where[0]}")
    where = first_beyond_magnitude(array) if bounded else None
    if where is not None:
        raise DemonstrationError(f"{prefix}{name} contains {array[where]:.6g} at {unit} {where[0]}, {BEYOND_MAGNITUDE}")


def _checked_t_x(t: Any, x: Any, prefix: str, name: str = "x", dims: tuple[int, ...] = (2, 3)) -> tuple[np.ndarray, np.ndarray]:
    """Validate times and positions (called ``name`` in messages, ``d`` in ``dims``); return float64 copies of both."""
    x = _as_float64(name, x, prefix)
    if x.ndim != 2 or x.shape[1] not in dims:
        shape = f"(n, {dims[0]})" if len(dims) == 1 else f"(n, d) with d in {dims}"
        raise DemonstrationError(f"{prefix}expected {name} of shape {shape}, got {x.shape}")
    n = x.shape[0]
    if n < 2:
        raise DemonstrationError(f"{prefix}expected at least 2 samples, got {n}")
    t = _as_float64("t", t, prefix)
    if t.shape != (n,):
        raise DemonstrationError(
            f"{prefix}expected t of shape ({n},) to match {name} {x.shape}, got {t.shape}"
        )
    _check_finite("t", t, prefix, bounded=False)  # a clock may count nanoseconds since 1970
    _check_finite(name, x, prefix)
    steps = np.flatnonzero(np.diff(t) <= 0.0)
    if steps.size:
        i = int(steps[0])
        raise DemonstrationError(
            f"{prefix}t must be strictly increasing, got t[{i + 1}] = {t[i + 1]:.6g} "
            f"<= t[{i}] = {t[i]:.6g}"
        )
    return t, x


def velocity_mismatch(t: np.ndarray, x: np.ndarray, xdot: np.ndarray) -> tuple[float, int]:
    """How far the velocities, integrated in time, miss the positions.

    The positions the velocities imply, ``x[0] + cumulative trapezoid of xdot``, are compared
    with the recorded ones; the largest distance is divided by the motion's extent (the
    largest distance of a sample from the start). Integrating, rather than differentiating
    the positions, averages noise out instead of amplifying it, so noisy but consistent
    recordings score near 0, and a bias or a wrong scale shows as the drift it causes. The
    last sample is not compared: its velocity is the arrival, zero by convention
    (:meth:`Demonstration.from_positions`), whatever the last step's speed.

    Args:
        t: shape (n,) [s], strictly increasing.
        x: shape (n, d).
        xdot: shape (n, d) [x units / s].

    Returns:
        ``(mismatch, sample)``: the relative miss and the sample where it is largest.
    """
    extent = float(np.linalg.norm(x - x[0], axis=1).max())
    t, x, xdot = t[:-1], x[:-1], xdot[:-1]  # the arrival is not compared
    if len(t) < 2:
        return 0.0, 0
    steps = np.diff(t)[:, None]
    implied = x[0] + np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(0.5 * steps * (xdot[1:] + xdot[:-1]), axis=0)])
    miss = np.linalg.norm(implied - x, axis=1)
    worst = int(np.argmax(miss))
    return float(miss[worst]) / extent, worst


def _named(demo: Demonstration) -> str:
    return f" ({demo.label})" if demo.label else ""


@dataclasses.dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstration: positions and velocities sampled along a motion to its goal.

    Arrays are copied to float64 and made read-only on construction, and validated:
    shapes, NaN/inf, at least 2 samples, strictly increasing time, a motion that
    actually goes somewhere (non-zero path length, start away from the goal), and
    velocities consistent with the positions: integrated in time they must follow the
    positions to within :data:`VELOCITY_RTOL` (25 %) of the motion's extent (see
    :func:`velocity_mismatch`). Velocities that contradict the positions (all zero while
    they move, another unit, another recording's) would teach the model a field that does
    not produce the demonstrated motion; ``check_velocities=False`` accepts them anyway.

    Attributes:
        t: Sample times, shape (n,) [s]. Strictly increasing; ``t[0]`` need not be 0.
        x: Positions, shape (n, d) with d in (2, 3), row per sample [data units, e.g. mm or m].
        xdot: Velocities, shape (n, d) [data units / s].
        goal: The goal the motion converges to, shape (d,). Defaults to ``x[-1]``.
        label: Optional name used in error messages (for example ``"LASA Angle[3]"``).
        check_velocities: refuse velocities inconsistent with the positions (default); False
            is the explicit opt-in for velocities that are not the positions' derivative.

    Equality is identity: two demonstrations with equal arrays are not ``==``.
    """

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    goal: np.ndarray | None = None
    label: str = ""
    check_velocities: bool = dataclasses.field(default=True, kw_only=True)

    def __post_init__(self) -> None:
        if not isinstance(self.label, str):
            raise DemonstrationError(
                f"expected label to be a str, got {type(self.label).__name__}"
            )
        if not isinstance(self.check_velocities, bool):
            raise DemonstrationError(
                f"expected check_velocities to be a bool, got {type(self.check_velocities).__name__}"
            )
        prefix = f"{self.label}: " if self.label else ""
        t, x = _checked_t_x(self.t, self.x, prefix)
        n, d = x.shape
        xdot = _as_float64("xdot", self.xdot, prefix)
        if xdot.shape != x.shape:
            raise DemonstrationError(
                f"{prefix}expected xdot of shape {x.shape} like x, got {xdot.shape}"
            )
        _check_finite("xdot", xdot, prefix, bounded=False)
        goal = x[-1].copy() if self.goal is None else _as_float64("goal", self.goal, prefix)
        if goal.shape != (d,):
            raise DemonstrationError(f"{prefix}expected goal of shape ({d},), got {goal.shape}")
        _check_finite("goal", goal, prefix, unit="entry")

        tol = _ZERO_MOTION_RTOL * max(np.abs(x).max(), np.abs(goal).max())
        path_length = np.linalg.norm(np.diff(x, axis=0), axis=1).sum()
        if path_length <= tol:
            raise DemonstrationError(
                f"{prefix}zero-length motion: path length {path_length:.3g} over {n} samples"
            )
        start_to_goal = np.linalg.norm(x[0] - goal)
        if start_to_goal <= tol:
            raise DemonstrationError(
                f"{prefix}the motion starts at its goal {_format_vector(goal)} "
                f"(distance {start_to_goal:.3g}): nothing to converge to"
            )
        if self.check_velocities:
            mismatch, worst = velocity_mismatch(t, x, xdot)
            if not mismatch <= VELOCITY_RTOL:
                raise DemonstrationError(
                    f"{prefix}the velocities do not match the positions: integrated in time they "
                    f"miss the recorded path by {100 * mismatch:.3g} % of the motion's extent at "
                    f"sample {worst} (at most {100 * VELOCITY_RTOL:g} % accepted); check their unit, "
                    "sign and time base, use Demonstration.from_positions to differentiate the "
                    "positions, or pass check_velocities=False to use them anyway"
                )

        for name, array in (("t", t), ("x", x), ("xdot", xdot), ("goal", goal)):
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @classmethod
    def from_positions(
        cls,
        t: np.ndarray,
        x: np.ndarray,
        goal: np.ndarray | None = None,
        *,
        label: str = "",
    ) -> Demonstration:
        """Build a demonstration from positions alone, differentiating them in time.

        Velocities are ``np.gradient(x, t, axis=0)`` (second-order central differences
        inside, first-order at the ends), with the velocity at the last sample set to
        zero: the motion is at rest on arrival.

        Args:
            t: Sample times, shape (n,) [s], strictly increasing.
            x: Positions, shape (n, d) with d in (2, 3).
            goal: Goal, shape (d,); defaults to ``x[-1]``.
            label: Optional name used in error messages.

        Returns:
            The validated demonstration.
        """
        prefix = f"{label}: " if label else ""
        t, x = _checked_t_x(t, x, prefix)
        xdot = np.gradient(x, t, axis=0)
        xdot[-1] = 0.0
        # the positions' own derivative: nothing to check them against
        return cls(t=t, x=x, xdot=xdot, goal=goal, label=label, check_velocities=False)

    @property
    def n_samples(self) -> int:
        """Number of samples n."""
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        """Dimension d of the positions (2 or 3)."""
        return self.x.shape[1]

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def mean_dt(self) -> float:
        """Mean sampling interval ``duration / (n - 1)`` [s]."""
        return self.duration / (self.n_samples - 1)

    @property
    def start(self) -> np.ndarray:
        """First position ``x[0]``, shape (d,), read-only."""
        return self.x[0]

    def __repr__(self) -> str:
        label = f"label={self.label!r}, " if self.label else ""
        return (
            f"Demonstration({label}n_samples={self.n_samples}, dim={self.dim}, "
            f"duration={self.duration:.4g} s, start={_format_vector(self.start)}, "
            f"goal={_format_vector(self.goal)})"
        )


def _threshold(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number >= 0 (inf for any), got {value!r}") from None
    if not value >= 0:
        raise ParameterError(f"{name} must be a number >= 0 (inf for any), got {value!r}")
    return value


def position_alignment_problem(spread: float, scale: float, max_goal_spread: float | None = None) -> str | None:
    """The rule of goal alignment for positions, one for Python and the command line.

    Alignment accepts a goal spread (the largest distance of a goal from the mean goal) up to
    ``max_goal_spread``, by default :data:`ALIGN_MAX_FRACTION` (10 %) of the motion's size.

    Args:
        spread: the goal spread [data units].
        scale: the motion's size: the largest distance of a sample from its demonstration's goal.
        max_goal_spread: the accepted spread [data units], ``inf`` for any; None for the default.

    Returns:
        None when alignment may go ahead, else the reason it may not (for the caller's error).
    """
    limit = ALIGN_MAX_FRACTION * scale if max_goal_spread is None else _threshold("max_goal_spread", max_goal_spread)
    if spread <= limit:
        return None
    which = f"the default {100 * ALIGN_MAX_FRACTION:g} % of the motion's size" if max_goal_spread is None else "max_goal_spread"
    return (
        f"goal spread {spread:.3g} ({100 * spread / scale:.3g} % of the motion's size {scale:.3g}) is above "
        f"the alignment limit {limit:.3g} ({which}): recordings of different tasks or frames? "
        "Raise max_goal_spread (cdsp fit --max-goal-spread; inf for any) to align anyway"
    )


def orientation_alignment_problem(angle: float, max_goal_angle: float | None = None) -> str | None:
    """The rule of goal alignment for orientations: a spread of the final orientations (the
    largest angle from their mean) up to ``max_goal_angle`` [rad], by default
    :data:`ALIGN_MAX_ANGLE`. Returns None or the reason, as :func:`position_alignment_problem`."""
    limit = ALIGN_MAX_ANGLE if max_goal_angle is None else _threshold("max_goal_angle", max_goal_angle)
    if angle <= limit:
        return None
    which = "the default" if max_goal_angle is None else "max_goal_angle"
    return (
        f"orientation goal spread {angle:.3g} rad is above the alignment limit {limit:.3g} rad "
        f"({which}): recordings of different tasks or frames? Raise max_goal_angle "
        "(cdsp fit --max-goal-angle; inf for any) to align anyway"
    )


def goal_spread(demos: Sequence[Demonstration]) -> tuple[float, float, int]:
    """How far the goals of demonstrations (of one dimension) spread.

    Returns:
        ``(spread, scale, worst)``: the largest distance of a goal from the mean goal [data
        units], the motion's size (the largest distance of a sample from its demonstration's
        goal), and the index of the demonstration whose goal is furthest from the mean.
    """
    goals = np.stack([demo.goal for demo in demos])
    offsets = np.linalg.norm(goals - goals.mean(axis=0), axis=1)
    worst = int(np.argmax(offsets))
    scale = max(float(np.linalg.norm(d.x - d.goal, axis=1).max()) for d in demos)
    return float(offsets[worst]), scale, worst


def check_common_goal(
    demos: Iterable[Demonstration],
    *,
    tol: float | None = None,
    align: bool = False,
    max_goal_spread: float | None = None,
) -> list[Demonstration]:
    """Check that demonstrations share a dimension and a goal, optionally aligning goals.

    The spread of the goals is the largest distance of a demonstration's goal from the
    mean goal.

    Args:
        demos: One or more demonstrations.
        tol: Largest accepted spread [data units]. Defaults to ``1e-6 * scale`` with
            ``scale`` the largest distance of any sample from its demonstration's goal.
        align: If true, translate every demonstration (positions and goal) so that its
            goal becomes the mean goal, instead of raising on a spread above ``tol``;
            provided the spread is within ``max_goal_spread``
            (:func:`position_alignment_problem`).
        max_goal_spread: Largest spread ``align`` accepts [data units]; default
            :data:`ALIGN_MAX_FRACTION` (10 %) of ``scale``; ``inf`` for any.

    Returns:
        The demonstrations as a new list: the same objects when ``align`` is false,
        translated copies when it is true.

    Raises:
        DemonstrationError: No demonstrations, an element that is not a Demonstration,
            mixed dimensions, a goal spread above ``tol`` (without ``align``) or above
            ``max_goal_spread`` (with it). Its ``index`` names the offending demonstration.
    """
    demos = list(demos)
    if not demos:
        raise DemonstrationError("expected at least one demonstration, got none")
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise DemonstrationError(
                f"demonstration {i}: expected a Demonstration, got {type(demo).__name__}",
                index=i,
            )
        if demo.dim != demos[0].dim:
            raise DemonstrationError(
                f"demonstration {i}{_named(demo)}: expected dimension {demos[0].dim} "
                f"like demonstration 0, got {demo.dim}",
                index=i,
            )
    if tol is None:
        tol = _GOAL_RTOL * max(np.linalg.norm(d.x - d.goal, axis=1).max() for d in demos)
    elif not (np.isfinite(tol) and tol >= 0.0):
        raise DemonstrationError(f"expected a finite tol >= 0, got {tol}")

    goals = np.stack([demo.goal for demo in demos])
    mean_goal = goals.mean(axis=0)
    spread, scale, worst = goal_spread(demos)
    if align:
        problem = position_alignment_problem(spread, scale, max_goal_spread)
        if problem is not None:
            raise DemonstrationError(f"demonstration {worst}{_named(demos[worst])}: {problem}", index=worst)
        return [
            dataclasses.replace(demo, x=demo.x + (mean_goal - demo.goal), goal=mean_goal)
            for demo in demos
        ]
    if spread > tol:
        raise DemonstrationError(
            f"demonstrations end at different goals: spread {spread:.3g} > tol {tol:.3g} "
            f"(demonstration {worst}{_named(demos[worst])} ends at "
            f"{_format_vector(goals[worst])}, the mean goal is {_format_vector(mean_goal)}); "
            "pass align=True to translate them onto the mean goal",
            index=worst,
        )
    return demos
