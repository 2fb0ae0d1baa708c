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
