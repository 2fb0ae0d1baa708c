"""The sigmoid network: Jacobian, training, physical-unit folding."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent.network import SigmoidNetwork, train_network


def test_state_jacobian_matches_finite_differences():
    """dy/dx = W^T diag(sigma') U_x^T agrees with central differences."""
    rng = np.random.default_rng(0)
    net = SigmoidNetwork(u=rng.normal(size=(9, 5)), w=rng.normal(size=(5, 4)), n_x=5)
    x, g = rng.normal(size=5), rng.normal(size=3)
    _, jac = net.state_jacobian(x, g)
    fd = np.column_stack([(net(x + e, g) - net(x - e, g)) / 2e-6 for e in 1e-6 * np.eye(5)])
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-8)


def test_training_fits_a_smooth_function_in_physical_units():
    """Trained on y = tanh(g - x) samples, the network's error is far below the data's spread."""
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, size=(400, 3)) * [1.0, 10.0, 0.1]  # very different scales per input
    g = rng.uniform(-1, 1, size=(400, 3))
    y = np.tanh(g - x / [1.0, 10.0, 0.1])
    net = train_network(x, g, y, n_hidden=20, weight_decay=1e-4, seed=0)
    assert np.sqrt(np.mean((net(x, g) - y) ** 2)) < 0.2 * y.std()


def test_bad_training_data_is_refused():
    """Mismatched rows and NaN samples raise ParameterError."""
    with pytest.raises(ParameterError, match="one row per sample"):
        train_network(np.zeros((5, 2)), np.zeros((4, 3)), np.zeros((5, 2)))
    x = np.zeros((5, 2))
    x[2, 0] = np.nan
    with pytest.raises(ParameterError, match="NaN"):
        train_network(x, np.zeros((5, 3)), np.zeros((5, 2)))


def test_goal_relative_network_is_translation_invariant_and_in_seed_form(training_trials, camera):
    """Trained on goal-relative inputs, the folded network W^T sigma(U^T [x; g; 1]) ignores a common shift of arm and goal."""
    from cdsp.intent import simulator as sim

    x, g, y = sim.training_arrays(training_trials, camera)
    net = train_network(x, g, y, weight_decay=1e-2, seed=0, max_iterations=50, inputs="goal_relative")
    assert net.u.shape == (28, 50)
    shift = np.array([0.1, -0.2, 0.05])
    moved = x.copy()
    moved[:, :12] += np.tile(shift, 4)  # positions move, velocities do not
    np.testing.assert_allclose(net(moved, g + shift), net(x, g), atol=1e-9)
    absolute = train_network(x, g, y, weight_decay=1e-2, seed=0, max_iterations=50)
    assert not np.allclose(absolute(moved, g + shift), absolute(x, g), atol=1e-3)
    with pytest.raises(ParameterError, match="inputs must be one of"):
        train_network(x, g, y, inputs="relative")
