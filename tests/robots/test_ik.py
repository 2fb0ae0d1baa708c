"""The differential-IK step: tracks a feasible twist, keeps every limit, posture in the null space."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from robots.ik import DifferentialIK


def test_feasible_twist_is_tracked(arm):
    """A small twist within the limits is produced almost exactly (J qdot = twist)."""
    ik = DifferentialIK(arm)
    twist = np.array([0.05, -0.02, 0.03, 0.1, 0.0, -0.1])
    step = ik.step(arm.neutral, twist)
    assert step.tracking_error < 1e-3 * np.linalg.norm(twist) + 1e-4
    assert not step.at_bound.any()


def test_huge_twist_respects_velocity_limits(arm):
    """A twist far beyond the arm's speed gives joint velocities on, never beyond, the limits."""
    ik = DifferentialIK(arm)
    step = ik.step(arm.neutral, np.array([5.0, 5.0, 5.0, 10.0, 10.0, 10.0]))
    assert np.all(np.abs(step.qdot) <= arm.limits.velocity + 1e-12)
    assert step.at_bound.any()


def test_position_limits_hold_after_the_euler_step(arm):
    """Next to a position limit, q + dt * qdot stays within it even when the twist pushes past."""
    ik = DifferentialIK(arm, dt=0.01)
    q = arm.neutral.copy()
    q[3] = arm.limits.upper[3] - 1e-3  # e1 almost at its upper limit
    _, _, jacobian = arm.pose_and_jacobian(q)
    twist = jacobian @ (np.eye(7)[3] * 1.5)  # the twist that would drive e1 up at full speed
    step = ik.step(q, twist, jacobian)
    q_next = q + 0.01 * step.qdot
    assert arm.limits.violations(q_next, step.qdot, atol=0.0) == []


def test_posture_task_does_not_change_the_task_velocity(arm):
    """The null-space posture term changes joint velocities but not the gripper twist."""
    twist = np.array([0.03, 0.01, -0.02, 0.0, 0.05, 0.0])
    q = arm.neutral + np.array([0.3, -0.2, 0.1, 0.2, -0.3, 0.2, 0.4])  # away from the posture
    without = DifferentialIK(arm, posture_weight=0.0).step(q, twist)
    with_posture = DifferentialIK(arm, posture_weight=1.0).step(q, twist)
    assert np.linalg.norm(with_posture.qdot - without.qdot) > 1e-3
    np.testing.assert_allclose(with_posture.achieved, without.achieved, atol=2e-4)


def test_build_is_inspectable_and_solve_matches_step(arm):
    """build() returns the QP (symmetric P, bounds around 0); solve() gives step()'s answer."""
    ik = DifferentialIK(arm)
    q = arm.neutral
    _, _, jacobian = arm.pose_and_jacobian(q)
    twist = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    problem = ik.build(q, jacobian, twist)
    np.testing.assert_allclose(problem.P, problem.P.T)
    assert np.all(problem.lower <= 0) and np.all(problem.upper >= 0)
    assert 0 < problem.sigma_min < 1
    np.testing.assert_allclose(ik.solve(problem), ik.step(q, twist, jacobian).qdot)


@pytest.mark.parametrize(
    ("options", "message"),
    [({"dt": 0.0}, "dt must be a positive"), ({"limit_gain": 1.5}, "limit_gain"), ({"solver": "nope"}, "not installed"),
     ({"damping": 0.0}, "damping must be > 0")],
)  # fmt: skip
def test_bad_options_are_refused(arm, options, message):
    """Bad IK options raise a ParameterError naming the option."""
    with pytest.raises(ParameterError, match=message):
        DifferentialIK(arm, **options)


def test_shortcut_and_qp_agree_when_no_bound_is_active(arm):
    """Inside the box, the linear-solve shortcut gives DAQP's solution."""
    import qpsolvers

    ik = DifferentialIK(arm)
    q = arm.neutral
    _, _, jacobian = arm.pose_and_jacobian(q)
    problem = ik.build(q, jacobian, np.array([0.02, -0.01, 0.01, 0.05, 0.0, 0.0]))
    reference = qpsolvers.solve_qp(problem.P, problem.c, lb=problem.lower, ub=problem.upper, solver="daqp")
    np.testing.assert_allclose(ik.solve(problem), reference, atol=1e-8)
