"""Tests of cdsp.primitives.warped: a field certified in warped coordinates, its rollouts and their guarantee."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp.data.warp import SLOPE, GaussianWarp
from cdsp.exceptions import CertificateError, ParameterError
from cdsp.learn.time_law import fit_time_law
from cdsp.primitives.warped import WarpedPrimitive
from tests.conftest import spiral_demonstrations

FAST = dict(n_components=2, refine_samples=100, refine_iterations=10)


@pytest.fixture(scope="module")
def demos():
    return spiral_demonstrations(2, n_samples=120)


@pytest.fixture(scope="module")
def model(demos):
    return cdsp.fit(demos, method="cdsp-warp", warp_options={"keep_plain": False, "steps": 30}, **FAST)


def test_the_velocity_is_the_latent_field_pulled_back(model):
    x = model.goal + model.length_scale * np.random.default_rng(0).uniform(-1.5, 1.5, size=(30, 2))
    y = model.latent_coordinates(x)
    h = 1e-6 * model.length_scale
    # dy/dt along the field equals the latent field at y (central differences: the warp's narrowest
    # steps have radii of 1e-3 L, where a one-sided difference's error is 1e-5 of the speed)
    ahead, behind = (model.latent_coordinates(x + s * h * model.velocity(x)) for s in (1.0, -1.0))
    assert np.allclose((ahead - behind) / (2 * h), model.latent.velocity(y), rtol=1e-4,
                       atol=1e-6 * np.abs(model.latent.velocity(y)).max())  # fmt: skip
    assert np.allclose(model.velocity(x[0]), model.velocity(x)[0])


def test_every_euler_step_shrinks_the_certified_distance_from_far_starts(model):
    starts = model.goal + model.length_scale * np.array([[10.0, -7.0], [0.01, 0.02], [-3.0, 4.0], [0.5, -0.9]])
    run = model.rollout(starts, model.time_scale / 20, until_converged=True, max_steps=100_000)
    assert run.converged and run.final_distance <= run.tol
    v = np.stack([model.generalised_squared_distance(run.x[:, j]) for j in range(4)])
    assert np.all(np.diff(v, axis=1) < 0)
    # the recorded velocities are the field's at the recorded states
    assert np.allclose(run.velocity[:, 0], model.velocity(run.x[:, 0]), rtol=1e-9, atol=1e-9)


def test_until_converged_stops_within_the_tolerance_in_x(model):
    tol = 1e-3 * model.length_scale
    run = model.rollout(model.goal + model.length_scale * np.array([0.7, 0.3]), model.time_scale / 50,
                        until_converged=True, tol=tol)  # fmt: skip
    assert run.converged and np.linalg.norm(run.x[-1] - model.goal) <= tol
    assert np.linalg.norm(run.x[-2] - model.goal) > tol  # and not later than needed


def test_pushes_and_goal_changes(model):
    x0 = model.goal + model.length_scale * np.array([0.8, -0.2])
    new_goal = model.goal + np.array([30.0, -10.0])
    run = model.rollout(x0, model.time_scale / 50, 2000, pushes={100: [20.0, 5.0]}, goal_changes={300: new_goal})
    assert run.converged and np.allclose(run.goal[-1], new_goal)
    jump = run.x[100] - run.x[99]  # one step of the field, then the push
    assert np.linalg.norm(jump - [20.0, 5.0]) < 2 * np.linalg.norm(run.x[99] - run.x[98]) + 1e-9
    moved = model.with_goal(new_goal)
    x = model.goal + model.length_scale * np.random.default_rng(1).normal(size=(10, 2))
    assert np.allclose(moved.velocity(x + new_goal - model.goal), model.velocity(x))
    assert moved.certified and moved.warp is model.warp


def test_save_and_load_give_the_same_field(model, tmp_path):
    again = cdsp.load(cdsp.save(model, tmp_path / "warp.json"))
    assert isinstance(again, WarpedPrimitive) and again.kind == "position-warp" and again.certified
    x = model.goal + model.length_scale * np.random.default_rng(2).normal(size=(20, 2))
    assert np.array_equal(again.velocity(x), model.velocity(x))
    assert again.info["selected"] == "warped" and again.info["warp_steps"] == model.warp.n_steps


def test_the_constructor_refuses_what_cannot_be_certified(model, demos):
    gmr = cdsp.fit(demos, method="gmr", n_components=2)
    with pytest.raises(CertificateError, match="latent field certified"):
        WarpedPrimitive(latent=gmr, warp=GaussianWarp.identity(2))
    with pytest.raises(ParameterError, match="dimension"):
        WarpedPrimitive(latent=model.latent, warp=GaussianWarp.identity(3))
    long_step = GaussianWarp(np.zeros((1, 2)), np.array([[0.9995 / SLOPE, 0.0]]), np.array([1.0]))  # margin 5e-4
    with pytest.raises(CertificateError, match="warp invertibility"):
        WarpedPrimitive(latent=model.latent, warp=long_step)
    law = fit_time_law(model.latent, [d.x - d.goal for d in demos], [d.t for d in demos])
    with pytest.raises(ParameterError, match="time law"):
        WarpedPrimitive(latent=model.latent.with_time_law(law), warp=model.warp)


def test_bad_states_are_refused(model):
    with pytest.raises(ParameterError, match="NaN"):
        model.velocity([np.nan, 0.0])
    with pytest.raises(ParameterError, match="shape"):
        model.rollout(np.zeros(3), 0.01, 10)
