"""Tests of cdsp.primitives.rollout: the one loop every primitive reproduces through.

The fields here are linear (``f(x) = -r (x - goal)``, one component, M = I), so every step of
the loop can be written out by hand: pushes, goal changes, sub-steps, the time law's restart,
divergence and convergence, for position, state-dependent, orientation and pose primitives.
"""

import warnings

import numpy as np
import pytest

import cdsp
from cdsp.exceptions import ParameterError, RolloutError
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.primitives.pose import PosePrimitive
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.protocol import Primitive, TimedPrimitive
from cdsp.primitives.rollout import DIVERGENCE_FACTOR, check_schedule
from cdsp.spaces import quaternion as quat
from cdsp.timing.time_law import TimedRun, TimeLaw
from tests.certificates.certificate_models import FAST, SD_FAST
from tests.primitives.linear_fields import RATE, euler, linear


def test_every_primitive_satisfies_the_protocol():
    field = linear(3)
    orientation = OrientationPrimitive(field, quat.IDENTITY)
    for primitive in (field, orientation, PosePrimitive(linear(3, goal=[1.0, 0.0, 0.0]), orientation)):
        assert isinstance(primitive, Primitive)
    assert isinstance(field, TimedPrimitive) and isinstance(orientation, TimedPrimitive)
    assert [p.kind for p in (field, orientation)] == ["position", "orientation"]


# --- position --------------------------------------------------------------------------------


def test_pushes_and_goal_changes_act_at_their_step_and_are_recorded():
    field = linear(goal=[1.0, -1.0])
    dt, push, new_goal = 0.1, np.array([0.5, 0.25]), np.array([3.0, 0.0])
    run = field.rollout([0.0, 0.0], dt, 6, pushes={2: push}, goal_changes={4: new_goal})
    x, goal, expected, goals = np.array([0.0, 0.0]), field.goal, [], []
    for i in range(7):
        if i == 2:
            x = x + push
        if i == 4:
            goal = new_goal
        expected.append(x)
        goals.append(goal)
        x = euler(x, goal, dt)
    np.testing.assert_allclose(run.x, expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(run.goal, goals)
    np.testing.assert_allclose(run.velocity, -RATE * (np.array(expected) - np.array(goals)), atol=1e-15)


def test_a_step_beyond_the_euler_limit_is_split_and_the_output_keeps_dt():
    field = linear()
    dt = 3.5 * field.euler_dt_limit
    n_sub = field.substeps(dt)
    assert n_sub == 4
    run = field.rollout([1.0, 2.0], dt, 3)
    x, expected = np.array([1.0, 2.0]), []
    for _ in range(4):
        expected.append(x)
        x = euler(x, field.goal, dt, n_sub)
    np.testing.assert_allclose(run.x, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.t, dt * np.arange(4))
    np.testing.assert_allclose(run.velocity[0], -RATE * np.array([1.0, 2.0]))  # the first sub-step's velocity


def test_until_converged_stops_at_the_first_state_within_tol_after_the_last_event():
    field = linear()
    run = field.rollout([1.0, 0.0], 0.1, until_converged=True, tol=1e-3, pushes={30: [0.0, 1.0]})
    distance = np.linalg.norm(run.x - run.goal, axis=1)
    assert run.converged and distance[-1] <= 1e-3 < distance[-2]
    assert len(run.t) > 31  # converged before the push, but the loop went on past it
    assert len(run.velocity) == len(run.x)


def test_many_starts_roll_out_as_the_single_ones():
    field = linear(goal=[0.5, 0.5])
    starts = np.array([[1.0, 0.0], [-2.0, 3.0]])
    together = field.rollout(starts, 0.05, 40, pushes={10: [0.1, 0.0]})
    for p, start in enumerate(starts):
        alone = field.rollout(start, 0.05, 40, pushes={10: [0.1, 0.0]})
        np.testing.assert_array_equal(together.x[:, p], alone.x)


def test_a_certified_divergence_raises_and_an_uncertified_one_stops():
    class Flipped(PositionPrimitive):  # a certified model whose rollout uses the opposite field
        def field_velocity(self, x, goal):
            return -super().field_velocity(x, goal)

    flipped = Flipped(**{name: getattr(linear(), name) for name in ("goal", "mixture", "a", "metric", "gamma")},
                      length_scale=1.0, time_scale=1.0)  # fmt: skip
    with pytest.raises(RolloutError, match="diverged") as caught:
        flipped.rollout([1.0, 0.0], 0.1, 10_000)
    assert caught.value.step > 0
    unstable = linear(rate=-RATE, method="gmr")
    run = unstable.rollout([1.0, 0.0], 0.1, 10_000)
    assert not run.converged and len(run.t) < 10_000
    assert np.abs(run.x[-1]).max() <= DIVERGENCE_FACTOR * 1.0


def test_the_time_law_restarts_at_a_push():
    """With a time law, the loop is TimedRun's step, restarted from the pushed state."""
    law = TimeLaw(level=np.linspace(1.0, 0.0, 101) ** 2, duration=1.0)
    field = linear().with_time_law(law)
    dt, push = 0.01, np.array([0.3, 0.0])
    run = field.rollout([1.0, 1.0], dt, 80, pushes={20: push})
    f = lambda z: -RATE * z  # goal 0: the centred field is the field
    x = np.array([[1.0, 1.0]])
    timed = TimedRun(law, f, np.eye(2), x, dt)
    expected = []
    for i in range(81):
        if i == 20:
            x = x + push
            timed.restart(i, x)
        expected.append(x[0])
        x = timed.step(f, x, f(x), i)[0] if timed.running(i) else x + dt * f(x)
    np.testing.assert_allclose(run.x, expected, rtol=0, atol=1e-14)
    assert not np.allclose(run.x, linear().rollout([1.0, 1.0], dt, 80, pushes={20: push}).x)


def test_shared_arguments_are_checked_once_for_every_kind():
    with pytest.raises(ParameterError, match="dt must be a positive"):
        check_schedule(0.0, 5, False, 10, None)
    with pytest.raises(ParameterError, match="give n_steps"):
        check_schedule(0.1, None, False, 10, None)
    with pytest.raises(ParameterError, match="n_steps must be >= 0"):
        check_schedule(0.1, -1, False, 10, None)
    with pytest.raises(ParameterError, match="duration must be a positive"):
        check_schedule(0.1, 5, False, 10, -1.0)
    assert check_schedule(0.1, None, True, 10, None).steps == 10
    for primitive, start in ((linear(), [0.0, 0.0]), (OrientationPrimitive(linear(3), quat.IDENTITY), quat.IDENTITY)):
        with pytest.raises(ParameterError, match="duration"):
            primitive.rollout(start, 0.1, 5, duration=0.0)


# --- state-dependent ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def state_dependent(spiral2d):
    return cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)


def test_a_state_dependent_primitive_rolls_out_through_the_same_loop(state_dependent):
    """The same field without its certificate (gmr numbers) gives the same states, and the region is watched."""
    same_field = PositionPrimitive(goal=state_dependent.goal, length_scale=state_dependent.length_scale,
                                   time_scale=state_dependent.time_scale, mixture=state_dependent.mixture,
                                   a=state_dependent.a, method="gmr")  # fmt: skip
    start = state_dependent.sample_certified_region(1, seed=3)[0]
    events = {"pushes": {15: 0.01 * state_dependent.length_scale * np.ones(2)}}
    with warnings.catch_warnings():
        warnings.simplefilter("error", cdsp.RegionWarning)
        run = state_dependent.rollout(start, 0.01, 50, **events)
    np.testing.assert_array_equal(run.x, same_field.rollout(start, 0.01, 50, **events).x)
    far = state_dependent.goal + 100.0 * state_dependent.length_scale
    with pytest.warns(cdsp.RegionWarning, match="left the certified region at step 0"):
        state_dependent.rollout(far, 0.01, 3)


# --- orientation and pose ---------------------------------------------------------------------


def test_an_orientation_rollout_integrates_the_tangent_and_moves_the_chart_at_events():
    goal, new_goal = quat.from_rotation_vector([0.0, 0.0, 0.5]), quat.from_rotation_vector([0.3, 0.0, 0.0])
    primitive = OrientationPrimitive(linear(3), goal)
    start, push, dt = quat.from_rotation_vector([0.4, -0.2, 0.1]), np.array([0.0, 0.1, 0.0]), 0.05
    run = primitive.rollout(start, dt, 12, pushes={3: push}, goal_changes={7: new_goal})
    e, current_goal, expected = primitive.tangent(start), goal, []
    for i in range(13):
        if i in (3, 7):
            q = quat.multiply(current_goal, quat.exp(0.5 * e))
            q = quat.multiply(quat.from_rotation_vector(push), q) if i == 3 else q
            current_goal = new_goal if i == 7 else current_goal
            e = quat.to_rotation_vector(quat.multiply(quat.conjugate(current_goal), q))
        expected.append(quat.multiply(current_goal, quat.exp(0.5 * e)))
        e = euler(e, 0.0, dt)
    np.testing.assert_allclose(np.abs(np.sum(run.q * np.array(expected), axis=1)), 1.0, atol=1e-14)
    np.testing.assert_array_equal(run.goal[7:], np.tile(new_goal, (6, 1)))
    np.testing.assert_allclose(run.angular_velocity[1], primitive.angular_velocity(run.q[1]), atol=1e-14)


def test_an_orientation_rollout_converges_and_reports_the_angle():
    primitive = OrientationPrimitive(linear(3), quat.IDENTITY)
    run = primitive.rollout(quat.from_rotation_vector([1.0, 0.0, 0.0]), 0.05, until_converged=True, tol=1e-5)
    assert run.converged and run.final_angle <= 1e-5 and len(run.t) < 500


def test_a_pose_runs_both_parts_on_one_clock_each_stopping_when_it_converges():
    position = linear(3, goal=[1.0, 2.0, 3.0])
    orientation = OrientationPrimitive(linear(3, rate=4 * RATE), quat.IDENTITY)
    pose = PosePrimitive(position, orientation)
    start_q = quat.from_rotation_vector([0.5, 0.0, 0.0])
    pushes = {5: ([0.1, 0.0, 0.0], None), 8: (None, [0.0, 0.2, 0.0])}
    run = pose.rollout([0.0, 0.0, 0.0], start_q, 0.01, until_converged=True, tol=1e-4, angle_tol=1e-4, pushes=pushes)
    moved = position.rollout([0.0, 0.0, 0.0], 0.01, until_converged=True, tol=1e-4, pushes={5: [0.1, 0.0, 0.0]})
    turned = orientation.rollout(start_q, 0.01, until_converged=True, tol=1e-4, pushes={8: [0.0, 0.2, 0.0]})
    assert len(turned.t) < len(moved.t) == len(run.t) and run.converged
    np.testing.assert_array_equal(run.position, moved.x)
    np.testing.assert_array_equal(run.quaternion[: len(turned.t)], turned.q)
    np.testing.assert_array_equal(run.quaternion[len(turned.t):], np.tile(turned.q[-1], (len(run.t) - len(turned.t), 1)))
    np.testing.assert_array_equal(run.angular_velocity[len(turned.t):], 0.0)  # the part that arrived rests
