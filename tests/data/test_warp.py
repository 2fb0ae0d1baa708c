"""Tests of cdsp.data.warp: the Gaussian-translation diffeomorphism, its Jacobian and its inverse."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.data import warp as warp_module
from cdsp.data.warp import SLOPE, GaussianWarp
from cdsp.exceptions import ParameterError


def random_warp(dim: int, steps: int, margin: float, seed: int = 0) -> GaussianWarp:
    """Steps at random centres, each translation as long as ``margin`` allows."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-1, 1, size=(steps, dim))
    radii = rng.uniform(0.1, 1.0, size=steps)
    directions = rng.normal(size=(steps, dim))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    vectors = directions * ((1.0 - margin) * radii / SLOPE)[:, None]
    return GaussianWarp(centres, vectors, radii)


@pytest.mark.parametrize("dim, margin", [(2, 0.1), (3, 0.1), (2, 1e-3)])
def test_the_inverse_undoes_the_warp_for_few_and_many_states(dim, margin):
    warp = random_warp(dim, 40, margin)
    assert np.allclose(warp.step_margins(), margin)
    z = np.random.default_rng(1).uniform(-2, 2, size=(500, dim))
    y = warp(z)
    assert np.abs(warp.inverse(y) - z).max() < 1e-11  # NumPy, many states
    for chunk in (y[:1], y[:5], y[:8]):  # CasADi, few states
        assert np.abs(warp.inverse(chunk) - z[: len(chunk)]).max() < 1e-11


def test_few_and_many_states_give_the_same_warp_and_jacobian():
    warp = random_warp(2, 30, 0.1)
    z = np.random.default_rng(2).normal(size=(40, 2))
    y_many, jac_many = warp.with_jacobian(z)
    few = [warp.with_jacobian(z[i : i + 4]) for i in range(0, 40, 4)]
    assert len(z) > warp_module._FEW_STATES
    assert np.abs(np.concatenate([f[0] for f in few]) - y_many).max() < 1e-13
    assert np.abs(np.concatenate([f[1] for f in few]) - jac_many).max() < 1e-12


def test_the_jacobian_is_the_derivative():
    warp = random_warp(3, 20, 0.1)
    z = np.random.default_rng(3).normal(size=(20, 3))
    _, jac = warp.with_jacobian(z)
    h = 1e-6
    numeric = np.stack([(warp(z + h * e) - warp(z - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    assert np.abs(numeric - jac).max() < 1e-7
    # invertible everywhere: det >= prod of the step margins
    assert np.linalg.det(jac).min() >= 0.1**20 * (1 - 1e-9)


def test_the_identity_and_the_round_trip():
    identity = GaussianWarp.identity(2)
    z = np.array([[0.3, -0.4], [2.0, 1.0]])
    assert identity.n_steps == 0 and np.array_equal(identity(z), z) and np.array_equal(identity.inverse(z), z)
    phi, phi_inverse = identity.casadi_functions()  # what the C export writes
    value, jacobian = phi(z[0])
    assert np.array_equal(np.asarray(value).ravel(), z[0]) and np.array_equal(np.asarray(jacobian).ravel(), [1, 0, 0, 1])
    assert np.array_equal(np.asarray(phi_inverse(z[1])).ravel(), z[1])
    warp = random_warp(2, 5, 0.2)
    again = GaussianWarp.from_dict(warp.to_dict(), 2)
    assert np.array_equal(again(z), warp(z))
    assert GaussianWarp.from_dict(identity.to_dict(), 2).n_steps == 0
    both = warp.then(random_warp(2, 3, 0.2, seed=5))
    assert both.n_steps == 8 and np.allclose(both(z), random_warp(2, 3, 0.2, seed=5)(warp(z)))


def test_malformed_warps_are_refused():
    with pytest.raises(ParameterError, match="shape"):
        GaussianWarp(np.zeros((2, 2)), np.zeros((3, 2)), np.ones(2))
    with pytest.raises(ParameterError, match="shape"):
        GaussianWarp.from_dict({"centres": [[0.0, 0.0, 0.0]], "vectors": [[0.0, 0.0, 0.0]], "radii": [1.0]}, 2)
    too_long = GaussianWarp(np.zeros((1, 2)), np.array([[2.0, 0.0]]), np.array([1.0]))
    assert too_long.step_margins()[0] < 0
    with pytest.raises(ParameterError, match="invertibility margin"):
        too_long.inverse(np.zeros((1, 2)))


def test_a_few_states_are_inverted_to_rounding_next_to_the_margin_floor():
    """The few-state inverse (fixed Newton iterations) is checked and redone where it has not converged."""
    rho = 0.3
    v = np.array([1.0, 0.4])
    v *= (1.0 - 1e-3) * rho / SLOPE / np.linalg.norm(v)  # invertibility margin 1e-3, the certificate's floor
    warp = GaussianWarp(np.array([[0.1, 0.0]]), v[None, :], np.array([rho]))
    y = warp(np.random.default_rng(0).uniform(-1.0, 1.0, size=(4000, 2)))
    few = np.vstack([warp.inverse(y[i : i + 4]) for i in range(0, len(y), 4)])
    # the step's derivative is 1e-3 there: a residual at rounding is 1e3 times that in the state
    assert np.abs(warp(few) - y).max() < 1e-12
    assert np.abs(few - warp.inverse(y)).max() < 1e-9


def test_phi_and_its_jacobian_at_the_origin_agree_with_the_rollout_functions():
    """``at_origin`` (NumPy, what a fit uses) gives what the CasADi functions of one state (a rollout's) give."""
    warp = random_warp(3, 25, 0.1, seed=4)
    origin, jac = warp.at_origin
    y, jac_casadi = warp.with_jacobian(np.zeros((1, 3)))  # one state: the CasADi path
    assert np.abs(origin - y[0]).max() < 1e-13 and np.abs(jac - jac_casadi[0]).max() < 1e-12
    assert not origin.flags.writeable and not jac.flags.writeable
    assert np.array_equal(GaussianWarp.identity(2).at_origin[0], np.zeros(2))


def test_a_step_far_from_a_state_leaves_its_amount_at_the_start_and_near_ones_are_solved():
    """States 8 radii or more from a step's centre keep exp(-|y - c|^2 / rho^2); the others solve s = k(y - s v)."""
    rho, c = 0.2, np.array([0.3, -0.1])
    v = np.array([1.0, 0.5]) / np.sqrt(1.25) * 0.9 * rho / SLOPE
    y = c + np.array([[0.0, 0.0], [0.1, 0.05], [0.25, -0.1], [8.0 * rho, 0.0], [3.0, 3.0]])
    amount = warp_module._step_amount(y, c, v, rho)
    assert np.abs(amount - np.exp(-np.sum((y - amount[:, None] * v - c) ** 2, axis=1) / rho**2)).max() < 1e-15
    far = np.sum((y - c) ** 2, axis=1) >= (warp_module._FAR * rho) ** 2
    assert far.sum() == 2 and np.array_equal(amount[far], np.exp(-np.sum((y[far] - c) ** 2, axis=1) / rho**2))
    assert warp_module._step_amount(np.zeros((0, 2)), c, v, rho).shape == (0,)
