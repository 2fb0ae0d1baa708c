"""benchmarks/robottasks_timing_bound.py: a test path replayed on the training demonstrations' mean timing."""

import numpy as np

from cdsp.spaces import quaternion as quat
from tests.conftest import benchmark_script


def _script():
    return benchmark_script("robottasks_timing_bound")


def _turn(angles, axis=(0.0, 0.0, 1.0)):
    return quat.from_rotation_vector(np.outer(angles, axis))


def _min_jerk(s):
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def test_the_same_timing_on_another_path_costs_nothing():
    script = _script()
    s = np.linspace(0.0, 1.0, 200)
    test = _turn(1.5 * (1.0 - _min_jerk(s)))
    train = [_turn(0.8 * (1.0 - _min_jerk(s)), (1.0, 0.0, 0.0))]  # another path, the same progress
    assert script.timing_bound(test, train) < 1e-3


def test_a_later_test_demonstration_keeps_its_timing_error():
    script = _script()
    s = np.linspace(0.0, 1.0, 200)
    test = _turn(1.5 * (1.0 - _min_jerk(s**1.5)))  # starts turning later than the training demonstrations
    train = [_turn(1.0 - _min_jerk(s)), _turn(1.0 - _min_jerk(s**0.9))]
    bound = script.timing_bound(test, train)
    assert bound > 0.05
    # the re-timed path is still the test demonstration's own path: no angle from it after time warping
    retimed = script.retimed(test, np.mean([script.progress(q) for q in train], axis=0))
    assert np.max(np.min(quat.distance(retimed[:, None], test[None]), axis=1)) < 0.02


def test_a_task_record_scores_each_test_demonstration():
    script = _script()
    s = np.linspace(0.0, 1.0, 100)
    demos = [np.hstack([np.zeros((len(s), 3)), _turn(1.0 - _min_jerk(s))]) for _ in range(7)]
    late = _turn(1.0 - _min_jerk(s**1.5))  # the same path, later
    demos.append(np.hstack([np.zeros((len(s), 3)), late]))
    record = script.task_record(np.stack(demos))
    same, later = record["test"]
    assert [same["demonstration"], later["demonstration"]] == [6, 7]
    assert max(v for k, v in same.items() if k not in ("demonstration", "training_demonstrations")) < 1e-9
    assert later["nearest_training_demonstration"] == min(later["training_demonstrations"]) > 0.05
    assert later["own_path_on_mean_timing"] > 0.05  # its own path on the training timing keeps the timing error
