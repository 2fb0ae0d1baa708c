"""Scoring an intention estimator on a reach: the seed's success criteria SC1 and SC2,
the time of inference, and correctness against the share of the reach observed.

An estimate *converges* at the first frame from which it names the true goal at every frame
up to the arrival at the goal. Frames are counted from motion onset.

- SC1: it converges before half the reach duration (onset to arrival) has passed.
- SC2: it converges before the palm enters the sphere around the goal whose radius is half
  the start-goal distance.
- Time of inference: convergence frame minus onset, times the frame period [s]; reaches that
  never converge count with the whole reach duration (so a method is not rewarded for
  converging only on easy reaches). The seed does not say how it averaged; we state ours.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Shares of the reach (onset to arrival) at which correctness is sampled [%].
PERCENT_OBSERVED = np.arange(0, 101, 5)


@dataclasses.dataclass(frozen=True)
class TrialScore:
    """Scores of one estimator on one reach.

    Attributes:
        converged_frame: first frame of convergence, or None.
        sc1, sc2: the success criteria.
        inference_time: seconds from onset to convergence (the reach duration if never).
        correct_at: correctness at each share of :data:`PERCENT_OBSERVED`, shape (21,).
    """

    converged_frame: int | None
    sc1: bool
    sc2: bool
    inference_time: float
    correct_at: np.ndarray


def converged_frame(indices: np.ndarray, truth: int, onset: int, arrival: int) -> int | None:
    """First frame in [onset, arrival] from which ``indices`` equals ``truth`` up to ``arrival``."""
    window = np.asarray(indices)[onset : arrival + 1] == truth
    if not window.size or not window[-1]:
        return None
    wrong = np.flatnonzero(~window)
    return onset + (int(wrong[-1]) + 1 if wrong.size else 0)


def score_trial(indices: np.ndarray, trial, frame_period: float) -> TrialScore:
    """Score per-frame goal indices (T,) on a :class:`~cdsp.intent.simulator.Trial`."""
    indices = np.asarray(indices)
    onset, arrival = trial.onset, trial.arrival
    frame = converged_frame(indices, trial.goal_index, onset, arrival)
    half = onset + 0.5 * (arrival - onset)
    sc1 = frame is not None and frame <= half
    sc2 = frame is not None and frame <= trial.sphere_entry
    duration = (arrival - onset) * frame_period
    time_s = duration if frame is None else (frame - onset) * frame_period
    at = np.round(onset + PERCENT_OBSERVED / 100.0 * (arrival - onset)).astype(int)
    return TrialScore(converged_frame=frame, sc1=bool(sc1), sc2=bool(sc2), inference_time=float(time_s),
                      correct_at=indices[at] == trial.goal_index)
