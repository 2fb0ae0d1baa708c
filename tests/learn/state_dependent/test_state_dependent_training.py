"""Tests of cdsp.learn.state_dependent.training: metric weights, corrective samples, training states."""

from __future__ import annotations

import numpy as np

from cdsp.certificates.region import Box
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.learn.options import StateDependentOptions
from cdsp.learn.state_dependent import training


def test_corrective_samples_pull_back_onto_the_demonstrations():
    """Perturbed states get the demonstrated velocity minus gain x perturbation; deterministic; off when spread is 0."""
    rng = np.random.default_rng(5)
    z, v = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    options = StateDependentOptions(correction_gain=4.0, correction_spread=0.1, correction_copies=2)
    zc, vc = training.corrective_samples(z, v, options, seed=3)
    assert zc.shape == vc.shape == (90, 2)
    np.testing.assert_array_equal(zc[:30], z)
    delta = zc[30:] - np.tile(z, (2, 1))
    np.testing.assert_allclose(vc[30:], np.tile(v, (2, 1)) - 4.0 * delta)
    assert 0.05 < delta.std() < 0.2
    np.testing.assert_array_equal(training.corrective_samples(z, v, options, seed=3)[0], zc)
    off = StateDependentOptions(correction_spread=0.0)
    assert training.corrective_samples(z, v, off, seed=3)[0] is z


def test_metric_mixture_widens_the_covariances_only():
    """The metric's weights keep the field's priors and means; covariances grow by s^2 I."""
    mixture = GaussianMixture(np.array([0.3, 0.7]), np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([np.eye(2) * 0.01] * 2))
    weights = training.metric_mixture(mixture, 0.25)
    np.testing.assert_array_equal(weights.priors, mixture.priors)
    np.testing.assert_array_equal(weights.means, mixture.means)
    np.testing.assert_allclose(weights.covariances, mixture.covariances + 0.0625 * np.eye(2))


def test_training_states_are_deterministic_in_the_box_and_distinct_from_the_pool():
    """Demonstration subsample + region Sobol states, and a pool from another scramble; the same for a seed."""
    box = Box([-1.0, -2.0], [3.0, 2.0])
    z = np.random.default_rng(0).uniform(-0.5, 0.5, size=(500, 2))
    options = StateDependentOptions(demo_points=40, region_points=32, pool_points=256)
    fixed, pool = training.training_states(z, box, options, seed=1)
    assert fixed.shape == (72, 2) and pool.shape == (256, 2)
    np.testing.assert_array_equal(fixed[:40], z[np.unique(np.linspace(0, 499, 40).round().astype(int))])
    assert np.all((pool >= box.lower) & (pool <= box.upper))
    assert np.min(np.linalg.norm(fixed[40:, None] - pool[None], axis=2)) > 1e-9
    again = training.training_states(z, box, options, seed=1)
    np.testing.assert_array_equal(again[0], fixed)
    np.testing.assert_array_equal(again[1], pool)
    assert not np.array_equal(training.training_states(z, box, options, seed=2)[1], pool)
