"""The RISE state identifier: convergence on a model-matched system, sub-steps, normalised units."""

import dataclasses

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.intent.anie import Anie
from cdsp.intent.network import SigmoidNetwork
from cdsp.intent.rise import Normalisation, RiseGains, RiseIdentifier, project


def _matched(seed=0, n=4, h=8):
    rng = np.random.default_rng(seed)
    true = SigmoidNetwork(u=rng.normal(size=(n + 4, h)), w=0.5 * rng.normal(size=(h, n)), n_x=n)
    return rng, true


def test_identification_error_shrinks_on_a_known_model():
    """Once per frame: tracking a trajectory of a known network from perturbed weights, |x - xhat_id| shrinks."""
    rng, true = _matched()
    n, ts = 4, 1.0 / 30.0
    start = true.with_weights(w=true.w + 0.3 * rng.normal(size=true.w.shape))
    identifier = RiseIdentifier(start, ts, substeps=1)
    g = np.array([0.3, -0.2, 0.1])
    x = np.zeros(n)
    identifier.reset(x + 0.2, g)  # the identifier starts away from the system
    errors = []
    for _ in range(300):
        x = x + ts * (true(x, g) - 0.5 * x)  # the system (the identifier knows only the network part)
        errors.append(np.linalg.norm(identifier.step(x, g)))
    assert np.mean(errors[-50:]) < 0.1 * np.mean(errors[:10])


def _reaching_network(rng, c=4.0, k=0.6, extra=4):
    """A network whose own dynamics reach the goal, ``x' ~ -k tanh(c (x - g) / 2)`` plus random bounded terms."""
    n = 3
    u = np.zeros((2 * n + 1, 2 * n + extra))
    w = np.zeros((2 * n + extra, n))
    for i in range(n):
        u[i, 2 * i], u[n + i, 2 * i], w[2 * i, i] = c, -c, -k
        u[i, 2 * i + 1], u[n + i, 2 * i + 1], w[2 * i + 1, i] = -c, c, k
    u[:, 2 * n :] = rng.normal(size=(2 * n + 1, extra))
    w[2 * n :] = 0.05 * rng.normal(size=(extra, n))
    return SigmoidNetwork(u=u, w=w, n_x=n)


@pytest.mark.parametrize("output", [None, np.array([0.3, 0.05, 0.1])], ids=["output_as_state", "output_own_scale"])
def test_state_error_decays_on_a_model_matched_simulation_with_sub_steps_and_scales(output):
    """The seed's claim (appendix D): on a system that is exactly a network of the model class (here one
    that reaches its goal), the sub-stepped identifier in normalised units drives x~ to zero, from a wrong
    start and with wrong weights, with the outputs scaled like the state (D = 1) or by their own scales.
    Tolerance: from 3 s on the RMS error stays below 1 % of its value over the first 0.1 s and below 2e-3
    (normalised units), and it keeps decreasing; the weights stay bounded."""
    rng = np.random.default_rng(1)
    true = _reaching_network(rng)
    ts = 1.0 / 30.0
    scales = Normalisation(np.array([0.1, 0.2, 0.05]), np.array([0.1, 0.2, 0.02]), output)
    start = true.with_weights(w=true.w + 0.1 * rng.normal(size=true.w.shape))
    identifier = RiseIdentifier(start, ts, RiseGains(), substeps=20, normalisation=scales)
    g = np.array([0.3, -0.2, 0.1])
    x = np.array([0.8, 0.3, 0.0])
    identifier.reset(x + 0.1 * scales.state, g)
    errors = []
    for _ in range(150):  # 5 s; the system integrated finely too (20 Euler steps per frame)
        for _ in range(20):
            x = x + ts / 20 * true(x, g)
        errors.append(float(np.sqrt(np.mean(identifier.step(x, g) ** 2))))
    errors = np.array(errors)
    assert np.all(np.isfinite(errors))
    assert errors[90:].max() < 0.01 * errors[:3].mean() and errors[90:].max() < 2e-3
    assert errors[120:].mean() < errors[90:120].mean()
    assert identifier.weight_change() < 2.0  # the projection keeps the weights in their ball


def test_normalised_weights_fold_back_exactly_and_sub_steps_change_the_integration():
    """Without adaptation the folded-back network is the offline one; one sub-step is the once-per-frame Euler step."""
    _, true = _matched(2)
    scales = Normalisation(np.array([0.1, 0.2, 0.05, 0.3]), np.array([0.1, 0.2, 0.02]))
    idle = RiseIdentifier(true, 1 / 30, RiseGains().scaled(0.0), normalisation=scales)
    assert not idle.adapting and idle.network is true
    moving = RiseIdentifier(true, 1 / 30, RiseGains(), normalisation=scales)
    folded = moving._fold_back()
    np.testing.assert_allclose(folded.u, true.u, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(folded.w, true.w, rtol=1e-13, atol=1e-15)
    g = np.zeros(3)
    runs = {}
    for substeps in (1, 10):
        identifier = RiseIdentifier(true, 1 / 30, RiseGains(), substeps=substeps)
        identifier.reset(np.zeros(4), g)
        runs[substeps] = identifier.step(0.1 * np.ones(4), g)
    # One Euler step of length Ts towards the target: x~ = (1 - k Ts) x~(0) - Ts f(0) exactly.
    expected = (1 - 20 / 30) * 0.1 * np.ones(4) - true(np.zeros(4), g) / 30
    np.testing.assert_allclose(runs[1], expected, rtol=1e-12)
    assert not np.allclose(runs[10], runs[1])


def test_sub_stepped_rise_with_zero_gains_equals_the_offline_model(network, camera, test_trials, subjects):
    """ANIE with RISE at zero adaptation gains (sub-stepped, normalised inputs and outputs) gives exactly the
    offline estimates."""
    from cdsp.intent import simulator as sim

    h = camera.state_measurement_matrix()
    x, g, _ = sim.training_arrays(test_trials, camera)
    scales = Normalisation.for_network(network, x, g)
    assert not np.allclose(scales.output, scales.state)
    offline = Anie(network, h, forgetting=0.97)
    zero = Anie(network, h, forgetting=0.97, online=RiseGains().scaled(0.0), online_substeps=20,
                online_normalisation=scales)
    for trial in test_trials[:2]:
        a = offline.infer(trial.z, trial.goals)
        b = zero.infer(trial.z, trial.goals)
        np.testing.assert_array_equal(a.indices, b.indices)
        np.testing.assert_array_equal(a.costs, b.costs)
        assert b.identifier_error is not None and np.all(np.isfinite(b.identifier_error))
    assert zero.network is network


def test_projection_removes_the_outward_part_on_the_boundary():
    """On the ball's boundary an outward update loses its radial part; inside it is unchanged."""
    theta = np.array([[3.0, 4.0]])
    update = np.array([[1.0, 1.0]])
    projected = project(theta, update, 5.0)
    assert abs(np.sum(projected * theta)) < 1e-12
    np.testing.assert_array_equal(project(theta, update, 10.0), update)


def test_bad_gains_scales_and_states_are_refused():
    """Non-positive feedback gains, negative adaptation gains, bad scales and wrongly sized states raise ParameterError."""
    with pytest.raises(ParameterError, match="gamma_w"):
        RiseGains(gamma_w=-0.1)
    with pytest.raises(ParameterError, match=" k "):
        RiseGains(k=0.0)
    with pytest.raises(ParameterError, match="factor"):
        RiseGains().scaled(-1.0)
    with pytest.raises(ParameterError, match="state scales"):
        Normalisation(np.array([1.0, 0.0]), np.ones(3))
    with pytest.raises(ParameterError, match="output scales"):
        Normalisation(np.ones(2), np.ones(3), np.array([1.0, -1.0]))
    with pytest.raises(ParameterError, match="outputs"):
        Normalisation.from_training(np.ones((4, 2)), np.ones((4, 3)), np.ones((3, 2)))
    net = SigmoidNetwork(u=np.zeros((8, 2)), w=np.zeros((2, 4)), n_x=4)
    with pytest.raises(ParameterError, match=r"shape \(4,\)"):
        RiseIdentifier(net, 0.1).reset(np.zeros(3), np.zeros(3))
    with pytest.raises(ParameterError, match="substeps"):
        RiseIdentifier(net, 0.1, substeps=0)
    with pytest.raises(ParameterError, match="normalisation"):
        RiseIdentifier(net, 0.1, normalisation=Normalisation(np.ones(3), np.ones(3)))
    with pytest.raises(ParameterError, match="normalisation"):
        RiseIdentifier(net, 0.1, normalisation=Normalisation(np.ones(4), np.ones(3), np.ones(3)))


def test_normalised_network_outputs_have_unit_spread_and_fold_back_exactly(network, camera, training_trials):
    """With :meth:`Normalisation.for_network` the normalised network's outputs v = W_v^T sigma(U_xi^T [xi; gamma; 1])
    have unit standard deviation over the training data (tolerance 1e-9: by construction, no output floored);
    folding back reproduces the physical network's outputs to 1e-10, before and after adaptation."""
    from cdsp.intent import simulator as sim
    from cdsp.intent.network import sigmoid

    x, g, _ = sim.training_arrays(training_trials, camera)
    norm = Normalisation.for_network(network, x, g)
    identifier = RiseIdentifier(network, 1 / 30, RiseGains(), normalisation=norm)

    def normalised_outputs(ident):
        return sigmoid((x / norm.state) @ ident.u_x + (g / norm.goal) @ ident.u_g + ident.u_b) @ ident.w

    v = normalised_outputs(identifier)
    np.testing.assert_allclose(v.std(axis=0), 1.0, atol=1e-9)
    # Inputs at unit spread too (state components floored at 0.1 x the largest spread excepted).
    floored = norm.state > x.std(axis=0) * (1 + 1e-12)
    np.testing.assert_allclose((x / norm.state).std(axis=0)[~floored], 1.0, atol=1e-12)
    y = network(x, g)
    np.testing.assert_allclose(identifier._fold_back()(x, g), y, rtol=1e-10, atol=1e-10 * np.abs(y).max())
    np.testing.assert_allclose(norm.output * v, y, rtol=1e-10, atol=1e-10 * np.abs(y).max())
    trial = training_trials[0]
    states = trial.z @ camera.state_measurement_matrix()
    identifier.reset(states[0], trial.goal)
    for state in states[1:40]:
        identifier.step(state, trial.goal)
    assert identifier.weight_change() > 1e-6  # the laws moved the weights
    adapted = identifier.network(x, g)
    np.testing.assert_allclose(adapted, norm.output * normalised_outputs(identifier), rtol=1e-10,
                               atol=1e-10 * np.abs(adapted).max())  # fmt: skip


def test_normalised_identifier_is_the_physical_identifier_mapped():
    """The identifier's dynamics in normalised units, xi' = D W_v^T sigma(.) + mu with D = s_v / s_x, are the
    physical ones: with no adaptation and a negligible sign term (the only nonlinear part of the feedback),
    s_x times the normalised error equals the physical identifier's error (to 1e-9 relative)."""
    rng, true = _matched(3)
    n, ts = 4, 1 / 30
    scales = Normalisation(np.array([0.1, 0.2, 0.05, 0.3]), np.array([0.1, 0.2, 0.02]), np.array([0.7, 0.03, 2.0, 0.4]))
    gains = dataclasses.replace(RiseGains().scaled(0.0), beta1=1e-300)
    physical = RiseIdentifier(true, ts, gains, substeps=5)
    normalised = RiseIdentifier(true, ts, gains, substeps=5, normalisation=scales)
    g = np.array([0.3, -0.2, 0.1])
    x = rng.normal(size=n)
    physical.reset(x, g)
    normalised.reset(x, g)
    for _ in range(60):
        x = x + ts * (true(x, g) - 0.5 * x) + 0.01 * rng.normal(size=n)
        e_phys = physical.step(x, g)
        e_norm = normalised.step(x, g)
        np.testing.assert_allclose(scales.state * e_norm, e_phys, rtol=1e-9, atol=1e-12)
    # With the output scaled like the state (D = 1) the weights in normalised units are the previous scheme's.
    same = RiseIdentifier(true, ts, normalisation=Normalisation(scales.state, scales.goal))
    np.testing.assert_allclose(same.w, true.w / scales.state[None, :], rtol=1e-14)
