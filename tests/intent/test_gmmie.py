"""G-MMIE, the gaze prior and the baselines."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent import simulator as sim
from cdsp.intent.baselines import GmmLibraryEstimator, nearest_goal
from cdsp.intent.camera import prefilter_steady_covariance
from cdsp.intent.gaze import prior_from_heatmap, prior_from_ray, uniform_prior
from cdsp.intent.gmmie import Gmmie, ReachingModel
from cdsp.intent.scoring import score_trial


@pytest.fixture(scope="module")
def gmmie(training_trials, camera):
    h = camera.state_measurement_matrix()
    paths = [(t.z @ h)[t.onset:, 9:12] for t in training_trials]
    model = ReachingModel.fit(paths, [t.goal for t in training_trials], sim.FRAME_PERIOD, n_components=4)
    return Gmmie(model, camera.rotation, prefilter_steady_covariance(sim.FRAME_PERIOD, 0.0095)[0, 0])


def test_reaching_model_converges_to_each_goal(gmmie):
    """with_goal moves the equilibrium: the field vanishes at each candidate and points to it nearby."""
    goals = np.array([[0.6, -0.3, 0.05], [0.7, 0.0, 0.08]])
    assert np.allclose(gmmie.model.velocities(goals, goals), 0.0, atol=1e-9)
    near = goals + 0.05
    assert np.all(np.sum(gmmie.model.velocities(near, goals) * (goals - near), axis=1) > 0)


def test_informative_gaze_infers_earlier_than_uniform(gmmie, subjects):
    """On reaches with informative gaze, the gaze prior converges earlier on average than uniform."""
    trials = [t for t in sim.simulate_session(subjects[0], 16, seed=11, switch_fraction=0.0) if t.gaze_informative]
    times = {"uniform": [], "gaze": []}
    for trial in trials:
        for name in times:
            prior = prior_from_heatmap(trial.gaze_map, trial.boxes) if name == "gaze" else None
            result = gmmie.infer(trial.z[:, 9:12], trial.z[:, 21:24], trial.goals, prior)
            times[name].append(score_trial(result.indices, trial, sim.FRAME_PERIOD).inference_time)
    assert len(trials) >= 8
    assert np.mean(times["gaze"]) < np.mean(times["uniform"])


def test_gaze_prior_follows_the_heat_map():
    """Mass goes to the box under the gaze blob; floor keeps the others possible; ray prior too."""
    heat = np.zeros((10, 10))
    heat[2, 2] = 1.0
    prior = prior_from_heatmap(heat, np.array([[1, 1, 4, 4], [6, 6, 9, 9]]), floor=0.1)
    np.testing.assert_allclose(prior, [0.95, 0.05])
    ray = prior_from_ray(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    assert ray[0] > 0.9
    np.testing.assert_allclose(uniform_prior(4), 0.25)
    with pytest.raises(ParameterError, match="at least one candidate"):
        uniform_prior(0)


def test_gmmie_refuses_bad_inputs(gmmie):
    """No goals, NaN measurements and a wrong prior size raise ParameterError."""
    z = np.zeros((5, 3))
    with pytest.raises(ParameterError, match="at least one candidate goal"):
        gmmie.infer(z, z, np.zeros((0, 3)))
    bad = z.copy()
    bad[2] = np.nan
    with pytest.raises(ParameterError, match="frame 2"):
        gmmie.infer(bad, z, np.ones((2, 3)))
    with pytest.raises(ParameterError, match="prior"):
        gmmie.infer(z, z, np.ones((2, 3)), prior=np.ones(3))


def test_baselines(test_trials, camera):
    """Nearest goal is right at arrival; the GMM library learns classes from watched reaches."""
    h = camera.state_measurement_matrix()
    library = GmmLibraryEstimator()
    for trial in test_trials:
        palm = (trial.z @ h)[:, 9:12]
        assert nearest_goal(palm, trial.goals)[trial.arrival] == trial.goal_index
        assert library.infer(palm, trial.goals).shape == (trial.n_frames,)
        library.learn(palm[trial.onset:])
    assert 1 <= len(library.classes) <= len(test_trials)
