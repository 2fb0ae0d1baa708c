"""Tests of cdsp.learn.training_data: the scaled data, bounded samples and scoring points at any sample rate."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp.learn import scoring, training_data
from cdsp.learn.constant_metric import candidate
from cdsp.learn.scoring import MixtureField

FAST = dict(n_components=3, refine_samples=100, refine_iterations=15)


def test_training_data_is_scaled_and_goal_centred(spiral2d):
    """z = (x - goal) / L with L the largest distance to the goal, v = xdot T / L, T the mean duration."""
    data = training_data.TrainingData.from_demonstrations(spiral2d)
    goal = spiral2d[0].goal
    length = max(np.linalg.norm(d.x - goal, axis=1).max() for d in spiral2d)
    assert data.length == length and data.duration == pytest.approx(np.mean([d.duration for d in spiral2d]))
    np.testing.assert_allclose(data.z, np.vstack([(d.x - goal) / length for d in spiral2d]))
    np.testing.assert_allclose(data.v, np.vstack([d.xdot * data.duration / length for d in spiral2d]))
    assert np.abs(data.z).max() <= 1.0 and data.scales == dict(goal=data.goal, length_scale=length,
                                                                time_scale=data.duration)  # fmt: skip


def test_even_subsample_keeps_the_ends():
    """An even subsample keeps the first and last sample and every index when there are few enough."""
    index = training_data.even_subsample(1000, 7)
    assert index[0] == 0 and index[-1] == 999 and len(index) == 7
    np.testing.assert_array_equal(training_data.even_subsample(5, 7), np.arange(5))


def _resampled(demos, factor):
    """The same motions sampled ``factor`` times as densely."""
    out = []
    for demo in demos:
        t = np.linspace(demo.t[0], demo.t[-1], (demo.n_samples - 1) * factor + 1)
        x = np.column_stack([np.interp(t, demo.t, demo.x[:, i]) for i in range(demo.dim)])
        out.append(cdsp.Demonstration.from_positions(t, x, goal=demo.goal))
    return out


def test_scoring_takes_a_fixed_number_of_steps_at_any_sample_rate(spiral2d, monkeypatch):
    """Scoring a candidate runs as many Euler steps for a 100x denser recording (SCORING_POINTS - 1 steps)."""
    p = cdsp.fit(spiral2d, **FAST)
    runs, real = [], scoring.euler_run

    def spy(field, starts, dts, n_steps):
        runs.append((len(starts), n_steps))
        return real(field, starts, dts, n_steps)

    monkeypatch.setattr(scoring, "euler_run", spy)
    scores = []
    for factor in (10, 100):  # 1991 and 19901 samples per demonstration, both above SCORING_POINTS
        demos = _resampled(spiral2d, factor)
        data = training_data.TrainingData.from_demonstrations(demos)
        paths, dts = data.paths, data.dts
        assert [len(path) for path in paths] == [training_data.SCORING_POINTS] * len(demos)
        scores.append(scoring.reproduction_sea(MixtureField(p.mixture, p.a), paths, dts))
    assert runs == [(len(spiral2d), training_data.SCORING_POINTS - 1)] * 2
    assert scores[0] == pytest.approx(scores[1], rel=1e-3)


def test_a_long_recording_is_subsampled_and_scored_on_bounded_points(spiral2d, monkeypatch):
    """A fit of 10x denser demonstrations uses at most MAX_FIT_SAMPLES each and scores on SCORING_POINTS."""
    monkeypatch.setattr(training_data, "MAX_FIT_SAMPLES", 500)
    scored = []
    real = candidate.data_reproduction_sea

    def spy(field, data):
        scored.append([len(z) for z in data.paths])
        return real(field, data)

    monkeypatch.setattr(candidate, "data_reproduction_sea", spy)
    p = cdsp.fit(_resampled(spiral2d, 10), **FAST)
    assert p.info["n_samples"] == 3 * 1991 and p.info["n_fit_samples"] == 3 * 500
    assert scored and all(lengths == [training_data.SCORING_POINTS] * 3 for lengths in scored)
