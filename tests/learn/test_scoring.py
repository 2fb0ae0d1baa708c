"""Tests of cdsp.learn.scoring: the linear baseline, the unchecked mixture field, reproduction errors."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp.learn.scoring import (
    MixtureField,
    baseline_velocity_mse,
    reproduction_sea,
    velocity_mse,
)


def test_baseline_is_the_best_linear_field():
    """The baseline's error is that of -c z with c by least squares (0 when the data is exactly linear)."""
    rng = np.random.default_rng(0)
    z = rng.normal(size=(50, 2))
    assert baseline_velocity_mse(z, -2.5 * z) == pytest.approx(0.0, abs=1e-12)
    v = -1.5 * z + rng.normal(size=(50, 2))
    errors = [np.mean(np.sum((v + c * z) ** 2, axis=1)) for c in np.linspace(0.0, 3.0, 301)]
    assert baseline_velocity_mse(z, v) <= min(errors)
    assert baseline_velocity_mse(z, z) == pytest.approx(np.mean(np.sum(z**2, axis=1)))  # c >= 0: the zero field


@pytest.mark.parametrize("method", ["cdsp", "gmr"])
def test_the_mixture_field_is_the_primitives_field_in_the_scaled_frame(spiral2d, method):
    """MixtureField gives exactly the primitive's velocity, in scaled coordinates (goal 0, L = T = 1)."""
    p = cdsp.fit(spiral2d, method=method, n_components=3, refine=False)
    field = MixtureField(p.mixture, p.a, p.b if method == "gmr" else None)
    x = p.goal + np.random.default_rng(0).normal(size=(20, 2)) * 50
    z = (x - p.goal) / p.length_scale
    np.testing.assert_allclose(field.velocity(z) * p.length_scale / p.time_scale, p.velocity(x), rtol=1e-12, atol=1e-12)
    assert velocity_mse(field, z, field.velocity(z)) == 0.0


def test_a_diverging_reproduction_scores_inf():
    """An expanding field's reproduction leaves every bound: its swept error area is inf, not a number."""
    from cdsp.data.gaussian_mixture import GaussianMixture

    mixture = GaussianMixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None])
    field = MixtureField(mixture, 50.0 * np.eye(2)[None])
    path = np.linspace([1.0, 0.5], [0.0, 0.0], 400)
    assert reproduction_sea(field, [path], [0.05]) == np.inf
    assert np.isfinite(reproduction_sea(MixtureField(mixture, -np.eye(2)[None]), [path], [0.01]))


@pytest.mark.parametrize("n_steps", [0, 1, 63, 64, 65, 300])
def test_euler_run_is_the_euler_loop_of_the_field(spiral2d, n_steps):
    """The CasADi run gives every state of the Euler loop of MixtureField.velocity, with b and a dt per start."""
    from cdsp.learn.scoring import EULER_CHUNK, euler_run

    assert EULER_CHUNK == 64  # the cases above straddle a chunk's end
    p = cdsp.fit(spiral2d, method="gmr", n_components=3)
    field = MixtureField(p.mixture, p.a, p.b)
    rng = np.random.default_rng(1)
    starts, dts = rng.normal(size=(5, 2)), rng.uniform(0.001, 0.01, 5)
    states = euler_run(field, starts, dts, n_steps)
    assert states.shape == (n_steps, 5, 2)
    state = starts
    for i in range(n_steps):
        state = state + dts[:, None] * field.velocity(state)
        np.testing.assert_allclose(states[i], state, rtol=1e-12, atol=1e-12)
    column = euler_run(field, starts, dts[:, None], n_steps)  # as the warp fit passes them
    np.testing.assert_array_equal(column, states)


def test_euler_run_in_3d_with_one_dt_for_all_starts(spiral2d):
    """A 3-D field, one step length for every start: the Euler loop's states."""
    from cdsp.data.gaussian_mixture import GaussianMixture
    from cdsp.learn.scoring import euler_run

    rng = np.random.default_rng(2)
    mixture = GaussianMixture(np.array([0.3, 0.7]), rng.normal(size=(2, 3)), np.array([np.eye(3), 2 * np.eye(3)]))
    field = MixtureField(mixture, np.array([-np.eye(3), -2 * np.eye(3) + 0.3 * rng.normal(size=(3, 3))]), rng.normal(size=(2, 3)))
    starts = rng.normal(size=(4, 3))
    states = euler_run(field, starts, 0.01, 130)
    state = starts
    for i in range(130):
        state = state + 0.01 * field.velocity(state)
        np.testing.assert_allclose(states[i], state, rtol=1e-12, atol=1e-12)
