"""Reach-by-reach adaptation of the output layer on a known model."""

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent.adaptation import SubjectAdaptation, one_step_error
from cdsp.intent.network import SigmoidNetwork


def _reach(net, x0, goal, ts, steps=40):
    xs = [x0]
    for _ in range(steps):
        xs.append(xs[-1] + ts * net(xs[-1], goal))
    return np.array(xs)


def test_adaptation_moves_the_model_towards_the_persons_dynamics():
    """Fed reaches of a 'person' whose W differs, the adapted model's one-step error on a new reach shrinks."""
    rng = np.random.default_rng(0)
    ts = 1.0 / 30.0
    person = SigmoidNetwork(u=0.3 * rng.normal(size=(28, 12)), w=rng.normal(size=(12, 24)), n_x=24)
    offline = person.with_weights(w=person.w + 0.5 * rng.normal(size=person.w.shape))
    adaptation = SubjectAdaptation(offline, ts, prior_weight=5.0, min_speed=0.0)
    goals = rng.normal(size=(6, 3))
    for goal in goals[:5]:
        assert adaptation.add_reach(_reach(person, 0.1 * rng.normal(size=24), goal, ts), goal) == 40
    test = _reach(person, 0.1 * rng.normal(size=24), goals[5], ts)
    before = one_step_error(offline, test, goals[5], ts)
    after = one_step_error(adaptation.network, test, goals[5], ts)
    assert after < 0.2 * before
    np.testing.assert_array_equal(adaptation.network.u, offline.u)  # only W adapts
    adaptation.reset()
    assert adaptation.network is offline


def test_adaptation_refuses_bad_inputs():
    """Wrong state sizes, NaN states and a non-positive prior weight raise ParameterError."""
    net = SigmoidNetwork(u=np.zeros((28, 3)), w=np.zeros((3, 24)), n_x=24)
    with pytest.raises(ParameterError, match="prior_weight"):
        SubjectAdaptation(net, 0.1, prior_weight=0.0)
    adaptation = SubjectAdaptation(net, 0.1)
    with pytest.raises(ParameterError, match=r"shape \(T, 24\)"):
        adaptation.add_reach(np.zeros((5, 20)), np.zeros(3))
    bad = np.zeros((5, 24))
    bad[1, 0] = np.nan
    with pytest.raises(ParameterError, match="finite states"):
        adaptation.add_reach(bad, np.zeros(3))
