"""benchmarks/orientation_retiming.py: the best monotone re-timing of a rollout."""

import numpy as np

from cdsp.spaces import quaternion as quat
from tests.conftest import benchmark_script


def _script():
    return benchmark_script("orientation_retiming")


def _turn(angles):
    return quat.from_rotation_vector(np.outer(angles, [0.0, 0.0, 1.0]))


def test_a_re_timed_copy_of_the_path_has_no_error_after_re_timing():
    best = _script().best_retimed_error
    path = _turn(np.linspace(1.0, 0.0, 400) ** 2)  # fast first, then slow
    reference = _turn(1.0 - (lambda s: 10 * s**3 - 15 * s**4 + 6 * s**5)(np.linspace(0.0, 1.0, 100)))
    assert best(path, reference) < 0.01
    assert np.mean(quat.distance(path[::4], reference)) > 0.1


def test_re_timing_cannot_remove_a_path_offset():
    best = _script().best_retimed_error
    reference = _turn(np.linspace(1.0, 0.0, 100))
    offset = quat.multiply(quat.from_rotation_vector([0.2, 0.0, 0.0]), _turn(np.linspace(1.0, 0.0, 300)))
    assert best(offset, reference) > 0.19
