"""The RISE state identifier on a known model."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent.network import SigmoidNetwork
from cdsp.intent.rise import RiseGains, RiseIdentifier, project


def test_identification_error_shrinks_on_a_known_model():
    """Tracking a trajectory of a known network from perturbed weights, |x - xhat_id| shrinks."""
    rng = np.random.default_rng(0)
    n, h, ts = 4, 8, 1.0 / 30.0
    true = SigmoidNetwork(u=rng.normal(size=(n + 4, h)), w=0.5 * rng.normal(size=(h, n)), n_x=n)
    start = true.with_weights(w=true.w + 0.3 * rng.normal(size=true.w.shape))
    identifier = RiseIdentifier(start, ts)
    g = np.array([0.3, -0.2, 0.1])
    x = np.zeros(n)
    identifier.reset(x + 0.2, g)  # the identifier starts away from the system
    errors = []
    for _ in range(300):
        x = x + ts * (true(x, g) - 0.5 * x)  # the system (the identifier knows only the network part)
        errors.append(np.linalg.norm(identifier.step(x, g)))
    assert np.mean(errors[-50:]) < 0.1 * np.mean(errors[:10])


def test_projection_removes_the_outward_part_on_the_boundary():
    """On the ball's boundary an outward update loses its radial part; inside it is unchanged."""
    theta = np.array([[3.0, 4.0]])
    update = np.array([[1.0, 1.0]])
    projected = project(theta, update, 5.0)
    assert abs(np.sum(projected * theta)) < 1e-12
    np.testing.assert_array_equal(project(theta, update, 10.0), update)


def test_bad_gains_and_states_are_refused():
    """Non-positive gains and wrongly sized states raise ParameterError."""
    with pytest.raises(ParameterError, match="gamma_w"):
        RiseGains(gamma_w=0.0)
    net = SigmoidNetwork(u=np.zeros((8, 2)), w=np.zeros((2, 4)), n_x=4)
    with pytest.raises(ParameterError, match=r"shape \(4,\)"):
        RiseIdentifier(net, 0.1).reset(np.zeros(3), np.zeros(3))
