"""toppra retiming of a joint path: limits respected, duration reported, path kept."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from robots.playback import reach
from robots.retiming import retime


@pytest.fixture(scope="module")
def joint_path(arm):
    position, quaternion = arm.forward_kinematics(arm.neutral)
    report = reach(arm, position + [0.1, -0.2, -0.15], quaternion)
    assert report.converged
    return report.q


def test_retimed_trajectory_respects_velocity_and_acceleration_limits(arm, joint_path):
    """Sampled every 0.5 ms, the trajectory keeps every joint within its velocity and acceleration limits."""
    result = retime(joint_path, arm.limits, sample_dt=5e-4)
    assert np.all(np.abs(result.qdot) <= arm.limits.velocity * (1 + 1e-9))
    assert np.all(np.abs(result.qddot) <= arm.limits.acceleration * (1 + 1e-9))
    assert np.all(result.q >= arm.limits.lower - 1e-9) and np.all(result.q <= arm.limits.upper + 1e-9)


def test_duration_is_reported_and_the_path_is_kept(arm, joint_path):
    """The trajectory starts and ends where the path does, at rest, after the reported duration."""
    result = retime(joint_path, arm.limits)
    assert 0.3 < result.duration < 10.0
    assert np.isclose(result.t[-1], result.duration)
    np.testing.assert_allclose(result.q[0], joint_path[0], atol=1e-9)
    np.testing.assert_allclose(result.q[-1], joint_path[-1], atol=1e-9)
    np.testing.assert_allclose(result.qdot[[0, -1]], 0.0, atol=1e-6)


def test_a_joint_bound_by_its_limit_sets_the_duration(arm):
    """A straight 1.2 rad move of e0 alone takes at least the bang-bang time of its limits."""
    path = np.tile(arm.neutral, (50, 1))
    path[:, 2] += np.linspace(0.0, 1.2, 50)
    result = retime(path, arm.limits)
    v, a = arm.limits.velocity[2], arm.limits.acceleration[2]
    fastest = 1.2 / v + v / a  # trapezoid: accelerate to v, cruise, decelerate
    assert fastest - 1e-6 <= result.duration < 1.1 * fastest


def test_a_path_that_does_not_move_is_refused(arm):
    """A constant path is a ParameterError (nothing to time-parameterise)."""
    with pytest.raises(ParameterError, match="moves less than"):
        retime(np.tile(arm.neutral, (10, 1)), arm.limits)
