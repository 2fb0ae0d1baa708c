"""Learning a time law: the demonstrations' mean progress, measured on the field's own paths.

The law itself (what a rollout runs) is :class:`cdsp.timing.time_law.TimeLaw`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.methods import CONSTANT_METRIC
from cdsp.timing.time_law import COUPLING, N_KNOTS, TimeLaw, lyapunov

#: Samples of each demonstration matched to the field's path, and the path's length in
#: multiples of the demonstration's duration.
MATCH_SAMPLES = 200


PATH_LENGTH = 4





def wants_time_law(timing: bool | None, method: str) -> bool:
    """Whether a fit learns a time law: ``timing`` True/False, or None for the methods that can.

    Raises:
        ParameterError: ``timing=True`` with a method that has no constant metric.
    """
    if timing and method not in CONSTANT_METRIC:
        raise ParameterError(f"timing needs a constant-metric method ({' or '.join(map(repr, CONSTANT_METRIC))}), got method {method!r}")
    return bool(timing) or (timing is None and method in CONSTANT_METRIC)


def monotone_alignment(cost: np.ndarray) -> np.ndarray:
    """For each row i of ``cost`` (n, m), the column j(i), non-decreasing from j(0) = 0, that
    minimises ``sum_i cost[i, j(i)]`` (dynamic programming; the end is free).

    Not dtw-python: its step patterns bound how far j moves per row, and here a fast field's
    finely sampled path may move many samples between two demonstration samples.
    """
    cost = np.asarray(cost, dtype=np.float64)
    columns = np.arange(cost.shape[1])
    total = np.full(cost.shape[1], np.inf)
    total[0] = cost[0, 0]
    back = np.empty(cost.shape, dtype=np.int64)
    for i in range(1, len(cost)):
        best = np.minimum.accumulate(total)
        back[i] = np.maximum.accumulate(np.where(total <= best, columns, 0))  # where that minimum sits
        total = cost[i] + best
    index = np.empty(len(cost), dtype=np.int64)
    index[-1] = int(np.argmin(total))
    for i in range(len(cost) - 1, 0, -1):
        index[i - 1] = back[i, index[i]]
    return index


def fit_time_law(field: Any, states: Sequence[np.ndarray], times: Sequence[np.ndarray], coupling: float = COUPLING) -> TimeLaw:
    """The demonstrations' mean progress, measured on the field's own paths.

    Each demonstration is matched, sample by sample and in order, to the field's path from its
    start (dynamic time warping with the start fixed); the progress at time t is ``V/V0`` at
    the matched point of that path. Measured on the path rather than on the demonstration,
    the progress never increases (V decreases along the field), also where a demonstration
    leaves the field's metric balls.

    Args:
        field: the certified field (constant metric) the law will run on, goal at 0.
        states: each demonstration's goal-centred states, shape (n_i, d).
        times: their time stamps [s], shape (n_i,).
        coupling: the gain of the coupling to the nominal reproduction from the
            demonstrations' starts (per duration; 0: none).

    Returns:
        The :class:`TimeLaw` with the demonstrations' mean duration.
    """
    knots = np.linspace(0.0, 1.0, N_KNOTS)
    samples, durations = [], []
    for x, t in zip(states, times):
        x, t = np.asarray(x, dtype=np.float64), np.asarray(t, dtype=np.float64)
        duration = float(t[-1] - t[0])
        if not duration > 0 or not np.linalg.norm(x[0]) > 0:
            raise ParameterError("a demonstration for a time law must start away from the goal and last a positive time")
        keep = np.unique(np.linspace(0, len(t) - 1, min(len(t), MATCH_SAMPLES)).astype(int))  # enough for the knots
        samples.append((x[keep], (t[keep] - t[0]) / duration))
        durations.append(duration)
    # the field's paths from all starts at once, at about half the matched samples' step
    step = float(np.mean(durations)) / (2 * (MATCH_SAMPLES - 1))
    starts = np.stack([x[0] for x, _ in samples]) + field.goal
    paths = field.rollout(starts, step, n_steps=2 * PATH_LENGTH * MATCH_SAMPLES).x - field.goal  # (m, p, d)
    curves = []
    for j, (x, u) in enumerate(samples):
        v_path, _ = lyapunov(field, paths[:, j])
        matched = monotone_alignment(np.linalg.norm(x[:, None, :] - paths[None, :, j], axis=2))
        curves.append(np.interp(knots, u, v_path[matched] / v_path[0]))
    level = np.minimum.accumulate(np.clip(np.mean(curves, axis=0), 0.0, 1.0))
    level[0] = 1.0
    return TimeLaw(level, float(np.mean(durations)), nominal_starts=np.stack([x[0] for x, _ in samples]), coupling=coupling)
