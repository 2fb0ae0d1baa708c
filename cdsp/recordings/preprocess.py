"""Turn a raw :class:`Recording` into a clean demonstration, each step optional and reported.

Steps, in order (each writes a line to the :class:`RecordingReport` when it changes or
checks something):

1. **Units**: positions multiplied by ``position_scale`` (e.g. 0.01 for cm -> m).
2. **Timestamps**: samples without a timestamp are dropped; time that runs backwards is an
   error (a recorder bug, or shuffled rows: nothing sensible to resample); samples that share
   a timestamp are merged (mean position, mean orientation); a step longer than
   ``max_gap_steps`` (100) median steps is an error naming the samples (a wrong timestamp, or
   a pause that is no part of the motion: resampling across it would fill the gap with up to
   billions of interpolated samples); an uneven clock (steps further
   than 1 % from the median, e.g. a gap where samples were lost) is resampled onto a uniform
   one (``resample="auto"``; ``"always"`` / ``"never"``): positions linearly, orientations
   by spherical linear interpolation (scipy's ``Slerp``). A uniform clock of more than
   :data:`MAX_RESAMPLE_GROWTH` times the samples read (a tiny ``dt``) is refused: no step
   allocates more than a bounded multiple of its input.
3. **Quaternions**: non-unit quaternions are an error unless ``normalize_quaternions``
   (an explicit opt-in: a norm far from 1 usually means a wrong column order); they are made
   sign-continuous (``q`` and ``-q`` are one rotation), and the flips are counted.
4. **Trimming** (``trim``): the still parts at the start and the end are cut, keeping one
   still sample at each end. Still means within ``still_fraction`` of the motion's extent
   of the first (last) position, and within ``still_angle`` of its orientation.
5. **Smoothing** (``smooth_hz``): a Kalman/RTS smoother (:mod:`.smoothing`) of positions, and
   of orientations in the tangent space at the final orientation; the position velocities
   are the smoother's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp.data.demonstration import Demonstration
from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import (
    DemonstrationError,
    ParameterError,
    QuaternionError,
    RecordingError,
)
from cdsp.recordings.recording import Recording
from cdsp.recordings.report import RecordingReport
from cdsp.recordings.smoothing import rts_smooth
from cdsp.spaces import quaternion as quat

RESAMPLE_MODES = ("auto", "always", "never")

#: Relative deviation of a step from the median step above which a clock counts as uneven.
UNEVEN_RTOL = 0.01

#: Default largest step between two samples, in median steps (``Preprocessing.max_gap_steps``).
MAX_GAP_STEPS = 100.0

#: Largest ratio of resampled to read samples: with steps of at most ``MAX_GAP_STEPS`` median
#: steps a recording on its median step grows by at most about half of that.
MAX_RESAMPLE_GROWTH = 100

#: Largest angle from the final orientation for smoothing in its tangent space [rad].
_MAX_SMOOTHING_ANGLE = 0.9 * np.pi


@dataclasses.dataclass(frozen=True)
class Preprocessing:
    """Which preprocessing steps to apply (see the module docstring).

    Attributes:
        position_scale: factor applied to positions (unit conversion), > 0.
        resample: ``"auto"`` (only uneven, gapped or duplicated clocks), ``"always"`` or ``"never"``.
        dt: step of the uniform clock [s]; default the median step of the recording.
        max_gap_steps: largest accepted step between two samples, in median steps; a longer
            one is an error (a wrong timestamp?) naming the samples.
        normalize_quaternions: divide quaternions by their norm instead of refusing non-unit ones.
        unit_tolerance: accepted ``| |q| - 1 |`` without normalisation.
        trim: cut the still parts at the start and the end.
        still_fraction: position tolerance of "still", a fraction of the largest distance
            of a sample from the final position.
        still_angle: orientation tolerance of "still" [rad].
        smooth_hz: cutoff of the Kalman/RTS smoother [Hz], or ``None`` for no smoothing.
    """

    position_scale: float = 1.0
    resample: str = "auto"
    dt: float | None = None
    max_gap_steps: float = MAX_GAP_STEPS
    normalize_quaternions: bool = False
    unit_tolerance: float = 1e-3
    trim: bool = False
    still_fraction: float = 0.01
    still_angle: float = 0.01
    smooth_hz: float | None = None

    def __post_init__(self) -> None:
        if self.resample not in RESAMPLE_MODES:
            raise ParameterError(f"resample must be one of {', '.join(RESAMPLE_MODES)}, got {self.resample!r}")
        if not (self.max_gap_steps >= 1):  # NaN fails too; inf accepts any gap
            raise ParameterError(f"max_gap_steps must be a number >= 1 (median steps), got {self.max_gap_steps}")
        for name in ("position_scale", "dt", "smooth_hz", "still_fraction", "still_angle", "unit_tolerance"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a positive number, got {value}")


KINDS = ("position", "orientation", "pose")


def preprocess(
    recording: Recording, options: Preprocessing = Preprocessing(), *, kind: str | None = None
) -> tuple[PoseDemonstration | Demonstration, RecordingReport]:
    """Clean one recording and make its demonstration.

    Args:
        recording: as read from its file.
        options: the steps to apply.
        kind: what the demonstration is for: ``"position"`` gives a
            :class:`~cdsp.Demonstration` of the positions (velocities from the smoother when
            smoothing, else by differentiation; zero at the last sample), ``"orientation"``
            and ``"pose"`` a :class:`~cdsp.PoseDemonstration`; ``None`` picks ``"pose"`` when
            the recording holds quaternions, else ``"position"``.

    Returns:
        ``(demonstration, report)``.

    Raises:
        RecordingError: time that runs backwards, too few samples left, non-unit quaternions
            (without ``normalize_quaternions``), no quaternions for an orientation or pose
            kind, a recording that does not move, an orientation too far from its goal to
            smooth; the message names the recording.
    """
    if kind is None:
        kind = "pose" if recording.has_orientation else "position"
    if kind not in KINDS:
        raise ParameterError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if kind != "position" and not recording.has_orientation:
        raise recording.error(f"no quaternion columns: a {kind} demonstration needs orientations ({recording.source})")
    report = RecordingReport(label=recording.label, path=recording.path, source=recording.source,
                             n_read=recording.n_samples)
    t = np.array(recording.t)
    p = np.array(recording.position)
    q = None if (recording.quaternion is None or kind == "position") else np.array(recording.quaternion)

    if options.position_scale != 1.0:
        p = p * options.position_scale
        report.note(f"positions scaled by {options.position_scale:g}")
    t, p, q, rows = _clean_clock(recording, t, p, q, options, report)
    _check_gaps(recording, t, rows, options.max_gap_steps)
    if q is not None:
        q = _clean_quaternions(recording, q, options, report)
    t, p, q = _resample(recording, t, p, q, options, report)
    if options.trim:
        t, p, q = _trim(recording, t, p, q, options, report)
    velocity = None
    if options.smooth_hz is not None:
        p, velocity, q = _smooth(recording, t, p, q, options.smooth_hz, report)

    t = t - t[0]
    report.n_kept = len(t)
    report.duration = float(t[-1])
    try:
        if kind != "position":
            demo: PoseDemonstration | Demonstration = PoseDemonstration(
                t=t, position=p, quaternion=q, label=recording.label
            )
        elif velocity is not None:
            velocity[-1] = 0.0  # at rest on arrival, as Demonstration.from_positions
            demo = Demonstration(t=t, x=p, xdot=velocity, label=recording.label)
        else:
            demo = Demonstration.from_positions(t, p, label=recording.label)
    except DemonstrationError as exc:
        message = str(exc)
        if not message.startswith(recording.label):
            message = f"{recording.label}: {message}"
        raise RecordingError(message, path=recording.path) from None
    return demo, report


def _clean_clock(recording, t, p, q, options, report):
    """Drop samples without time, refuse time running backwards, merge duplicates.

    Returns ``(t, p, q, rows)``, ``rows`` the index of each kept sample in the recording as read
    (the first of a merged group), for messages.
    """
    rows = np.arange(len(t))
    missing = np.isnan(t)
    if missing.any():
        if options.resample == "never":
            raise recording.error(
                f"{int(missing.sum())} sample(s) have no timestamp (first: sample {int(np.argmax(missing))}); "
                "allow resampling to drop them and fill the gap"
            )
        keep = ~missing
        t, p, rows = t[keep], p[keep], rows[keep]
        q = None if q is None else q[keep]
        report.note(f"dropped {int(missing.sum())} sample(s) without a timestamp")
    if len(t) < 2:
        raise recording.error(f"{len(t)} sample(s) with a timestamp: a demonstration needs at least 2")
    steps = np.diff(t)
    backwards = np.flatnonzero(steps < 0)
    if backwards.size:
        i = int(backwards[0])
        raise recording.error(
            f"time runs backwards: t = {t[i + 1]:.9g} s at sample {rows[i + 1]} after {t[i]:.9g} s at sample {rows[i]} "
            f"({backwards.size} decreasing step(s)); sort or fix the recording"
        )
    duplicate = steps == 0
    if duplicate.any():
        if options.resample == "never":
            raise recording.error(
                f"{int(duplicate.sum())} repeated timestamp(s) (first at sample {int(np.argmax(duplicate)) + 1}); "
                "allow resampling to merge them"
            )
        group = np.concatenate([[0], np.cumsum(~duplicate)])
        n_groups = int(group[-1]) + 1
        counts = np.bincount(group, minlength=n_groups)[:, None]
        first_of_group = np.concatenate([[True], ~duplicate])
        t, rows = t[first_of_group], rows[first_of_group]
        p = np.stack([np.bincount(group, weights=p[:, k]) for k in range(p.shape[1])], axis=1) / counts
        if q is not None:
            q = quat.make_continuous(q)
            q = np.stack([np.bincount(group, weights=q[:, k]) for k in range(4)], axis=1) / counts
            q = q / np.linalg.norm(q, axis=1, keepdims=True)
        report.note(f"merged {int(duplicate.sum())} sample(s) with a repeated timestamp (mean of each group)")
        if len(t) < 2:
            raise recording.error("all samples share one timestamp: a demonstration needs at least 2 times")
    return t, p, q, rows


def _check_gaps(recording, t, rows, max_gap_steps):
    """Refuse a step far beyond the median step: a wrong timestamp, not a clock to resample."""
    steps = np.diff(t)
    median = float(np.median(steps))
    ratios = steps / median
    i = int(np.argmax(ratios))
    if ratios[i] > max_gap_steps:
        raise recording.error(
            f"a gap of {steps[i]:.4g} s between sample {rows[i]} (t = {t[i]:.9g} s) and sample "
            f"{rows[i + 1]} (t = {t[i + 1]:.9g} s) is {ratios[i]:.3g} times the median step "
            f"{median:.4g} s (at most {max_gap_steps:g} accepted): a wrong timestamp? Fix or cut "
            "the recording, or raise Preprocessing(max_gap_steps=...) to keep the gap"
        )


def _clean_quaternions(recording, q, options, report):
    norms = np.linalg.norm(q, axis=1)
    off = np.abs(norms - 1.0)
    worst = int(np.argmax(off))
    if options.normalize_quaternions:
        try:
            q = quat.check_unit(q, f"{recording.label}: quaternion", normalize=True)
        except QuaternionError as exc:
            raise RecordingError(str(exc), path=recording.path) from None
        if off[worst] > 1e-12:
            report.note(f"normalised quaternions (largest | |q| - 1 | was {off[worst]:.3g} at sample {worst})")
    elif off[worst] > options.unit_tolerance:
        raise recording.error(
            f"quaternion at sample {worst} is not unit: norm {norms[worst]:.6g} (tolerance "
            f"{options.unit_tolerance:g}); check the column order (w, x, y, z or x, y, z, w) and "
            "units, or opt in to normalising"
        )
    else:
        q = q / norms[:, None]  # within tolerance: rounding of the file's digits
    flips = int(np.count_nonzero(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0))
    q = quat.make_continuous(q)
    if flips:
        report.note(f"quaternion signs made continuous ({flips} flip(s) of q to -q)")
    return q


def _resample(recording, t, p, q, options, report):
    steps = np.diff(t)
    median = float(np.median(steps))
    uneven = bool(np.any(np.abs(steps - median) > UNEVEN_RTOL * median))
    wanted = options.resample == "always" or (options.resample == "auto" and (uneven or options.dt is not None))
    if not wanted:
        if uneven:
            report.note(f"uneven clock kept (steps {steps.min():.4g} to {steps.max():.4g} s)")
        return t, p, q
    dt = options.dt if options.dt is not None else median
    n = (t[-1] - t[0]) / dt + 1
    if n > MAX_RESAMPLE_GROWTH * len(t):  # checked before allocating anything
        raise recording.error(
            f"a uniform clock of step {dt:.4g} s over {t[-1] - t[0]:.4g} s would make {n:.3g} samples "
            f"from {len(t)}, more than {MAX_RESAMPLE_GROWTH} times as many: choose a larger dt"
            + ("" if options.dt is not None else " (or fix the gaps in the clock)")
        )
    n = int(round(n))
    if n < 2:
        raise recording.error(f"a uniform clock of step {dt:g} s leaves {n} sample(s) over {t[-1] - t[0]:.4g} s")
    grid = np.linspace(t[0], t[-1], n)  # both ends kept exactly: the goal does not move
    p = np.stack([np.interp(grid, t, p[:, k]) for k in range(p.shape[1])], axis=1)
    if q is not None:
        from scipy.spatial.transform import Rotation, Slerp

        slerp = Slerp(t, Rotation.from_quat(quat.to_xyzw(q)))
        resampled = quat.from_xyzw(slerp(grid).as_quat())
        if np.dot(resampled[0], q[0]) < 0:
            resampled = -resampled
        q = quat.make_continuous(resampled)
    why = f"uneven clock, steps {steps.min():.4g} to {steps.max():.4g} s" if uneven else "requested"
    report.note(f"resampled {len(t)} -> {n} samples on a uniform clock of step {grid[1] - grid[0]:.6g} s ({why})")
    return grid, p, q


def _trim(recording, t, p, q, options, report):
    extent = float(np.linalg.norm(p - p[-1], axis=1).max())
    tol = options.still_fraction * extent

    def moved(i, j):
        away = np.linalg.norm(p[i] - p[j], axis=-1) > tol
        if q is not None:
            away |= quat.distance(q[i], q[j]) > options.still_angle
        return away

    everything = np.arange(len(t))
    start_moves = np.flatnonzero(moved(everything, 0))
    end_moves = np.flatnonzero(moved(everything, len(t) - 1))
    if not start_moves.size or not end_moves.size:
        raise recording.error("the recording does not move (every sample is still): nothing to learn")
    first = max(int(start_moves[0]) - 1, 0)
    last = min(int(end_moves[-1]) + 1, len(t) - 1)
    if last - first + 1 < 3:
        raise recording.error(f"only {last - first + 1} samples move: too short to learn from")
    cut_start, cut_end = first, len(t) - 1 - last
    if cut_start or cut_end:
        report.note(
            f"trimmed still parts: {cut_start} sample(s) ({t[first] - t[0]:.3g} s) at the start, "
            f"{cut_end} ({t[-1] - t[last]:.3g} s) at the end"
        )
    else:
        report.note("no still part to trim")
    keep = slice(first, last + 1)
    t, p_kept = t[keep], p[keep].copy()
    p_kept[-1] = p[-1]  # the rest pose at the end stays the goal (it was within tolerance)
    q_kept = None
    if q is not None:
        q_kept = q[keep].copy()
        q_kept[-1] = q[-1]
    return t, p_kept, q_kept


def _smooth(recording, t, p, q, cutoff_hz, report):
    p_smooth, velocity = rts_smooth(t, p, cutoff_hz)
    # The recorded final pose is the goal (as trimming keeps it): recordings that share a goal
    # must still share it after smoothing, and the motion ends at rest there.
    p_smooth[-1], velocity[-1] = p[-1], 0.0
    change = float(np.abs(p_smooth - p).max())
    text = f"Kalman/RTS smoothing, cutoff {cutoff_hz:g} Hz: positions moved by up to {change:.3g}"
    if q is not None:
        goal = q[-1]
        e = quat.to_rotation_vector(quat.multiply(quat.conjugate(goal), q))
        angle = float(np.linalg.norm(e, axis=1).max())
        if angle > _MAX_SMOOTHING_ANGLE:
            raise recording.error(
                f"orientation turns {np.degrees(angle):.0f} deg away from its final orientation: "
                "too far to smooth in its tangent space; do not smooth this recording"
            )
        e_smooth, _ = rts_smooth(t, e, cutoff_hz)
        e_smooth[-1] = 0.0
        q_smooth = quat.multiply(goal, quat.from_rotation_vector(e_smooth))
        text += f", orientations by up to {float(np.max(quat.distance(q_smooth, q))):.3g} rad"
        q = q_smooth
    report.note(text)
    return p_smooth, velocity, q
