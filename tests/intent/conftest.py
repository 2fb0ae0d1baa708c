"""Small synthetic data shared by the intent tests (fixed seeds, well under a second to make)."""

import pytest

from cdsp.intent import simulator as sim
from cdsp.intent.network import train_network


@pytest.fixture(scope="session")
def camera():
    return sim.default_camera()


@pytest.fixture(scope="session")
def subjects():
    return sim.default_subjects(2, seed=0)


@pytest.fixture(scope="session")
def training_trials(subjects):
    return sim.simulate_session(subjects[0], 10, seed=1, clutter_fraction=0.0, switch_fraction=0.0)


@pytest.fixture(scope="session")
def network(training_trials, camera):
    return train_network(*sim.training_arrays(training_trials, camera), weight_decay=1e-2, seed=0, max_iterations=150)


@pytest.fixture(scope="session")
def test_trials(subjects):
    return sim.simulate_session(subjects[0], 4, seed=2)
