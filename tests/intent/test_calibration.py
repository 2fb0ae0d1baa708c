"""Noise levels of ANIE calibrated from the camera's noise and the training residuals."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent import calibration
from cdsp.intent import simulator as sim
from cdsp.intent.camera import prefilter_steady_covariance


def test_measurement_noise_is_the_prefilters_steady_covariance_per_coordinate():
    """Sigma_z couples each coordinate's position and velocity with the pre-filter's steady covariance."""
    sigma = calibration.measurement_noise(sim.FRAME_PERIOD, 0.01)
    steady = prefilter_steady_covariance(sim.FRAME_PERIOD, 0.01)
    assert sigma.shape == (24, 24)
    np.testing.assert_allclose(np.diag(sigma)[:12], steady[0, 0])
    np.testing.assert_allclose(np.diag(sigma)[12:], steady[1, 1])
    np.testing.assert_allclose(sigma[3, 15], steady[0, 1])
    assert sigma[3, 16] == 0.0
    assert np.all(np.linalg.eigvalsh(sigma) > 0)
    with pytest.raises(ParameterError, match="noise_std"):
        calibration.measurement_noise(sim.FRAME_PERIOD, 0.0)


def test_process_noise_is_the_variance_of_the_one_step_residual(network, training_trials, camera):
    """Q's diagonal is the variance of x_{t+1} - f(x_t, g) on the training samples."""
    x, g, y = sim.training_arrays(training_trials, camera)
    q = calibration.process_noise(network, x, g, y, sim.FRAME_PERIOD)
    residual = sim.FRAME_PERIOD * (y - network(x, g))
    np.testing.assert_allclose(np.diag(q), np.var(residual, axis=0))
    assert np.count_nonzero(q - np.diag(np.diag(q))) == 0
    with pytest.raises(ParameterError, match="expected states"):
        calibration.process_noise(network, x[:, :20], g, y, sim.FRAME_PERIOD)
