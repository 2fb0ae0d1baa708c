"""ANIE: bad inputs give clear errors; a run produces consistent per-frame estimates."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent.anie import Anie
from cdsp.intent.rise import RiseGains


def test_no_goals_nan_measurements_and_wrong_state_size_are_refused(network, camera, test_trials):
    """Empty goal sets, NaN frames and a measurement matrix of the wrong size raise ParameterError."""
    h = camera.state_measurement_matrix()
    anie = Anie(network, h)
    trial = test_trials[0]
    with pytest.raises(ParameterError, match="at least one candidate goal"):
        anie.infer(trial.z, np.zeros((0, 3)))
    z = trial.z.copy()
    z[5, 3] = np.nan
    with pytest.raises(ParameterError, match="NaN or inf at frame 5"):
        anie.infer(z, trial.goals)
    with pytest.raises(ParameterError, match=r"measurements of shape \(T, 24\)"):
        anie.infer(trial.z[:, :20], trial.goals)
    with pytest.raises(ParameterError, match=r"measurement matrix of shape \(m, 24\)"):
        Anie(network, np.eye(20))
    with pytest.raises(ParameterError, match="m_step"):
        Anie(network, h, m_step="newton")


@pytest.mark.parametrize("q_terms", ["full", "point"])
def test_direct_evaluation_picks_the_least_accumulated_cost(network, camera, test_trials, q_terms):
    """At every frame the direct M-step's estimate is the candidate with the least accumulated cost."""
    trial = test_trials[1]
    result = Anie(network, camera.state_measurement_matrix(), q_terms=q_terms).infer(trial.z, trial.goals)
    assert result.indices.shape == (trial.n_frames,)
    np.testing.assert_array_equal(result.indices[1:], np.argmin(result.costs[1:], axis=1))
    assert np.all(np.isfinite(result.states))


def test_gradem_moves_the_continuous_estimate_and_online_learning_changes_the_weights(network, camera, test_trials):
    """GradEM changes g in R^3 from its start; the RISE update changes the network's weights."""
    trial = test_trials[2]
    h = camera.state_measurement_matrix()
    gradem = Anie(network, h, m_step="gradem", q_terms="point", newton_iterations=2)
    result = gradem.infer(trial.z[:15], trial.goals)
    assert np.linalg.norm(result.goals[-1] - trial.goals[0]) > 1e-3
    online = Anie(network, h, q_terms="point", online=RiseGains())
    online.infer(trial.z, trial.goals)
    assert not np.allclose(online.network.w, network.w)
    online.reset_adaptation()
    np.testing.assert_array_equal(online.network.w, network.w)


def test_per_goal_e_step_does_not_depend_on_the_first_guess(network, camera, test_trials):
    """With one EKF per candidate the estimates are the same whatever g_hat_0; bad settings are refused."""
    trial = test_trials[3]
    h = camera.state_measurement_matrix()
    anie = Anie(network, h, forgetting=0.97)
    runs = [anie.infer(trial.z, trial.goals, initial_goal=g).indices for g in trial.goals]
    for run in runs[1:]:
        np.testing.assert_array_equal(run[1:], runs[0][1:])
    with pytest.raises(ParameterError, match="per_goal"):
        Anie(network, h, m_step="gradem", e_step="per_goal")
    with pytest.raises(ParameterError, match="forgetting"):
        Anie(network, h, forgetting=1.5)
    with pytest.raises(ParameterError, match="e_step"):
        Anie(network, h, e_step="each")
