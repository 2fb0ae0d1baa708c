"""Closed-loop playback: limits at every tick, convergence after a push and a goal change."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from robots.playback import GoalChange, Push, play, reach

POSITION_TOL = 5e-3  # [m], the acceptance bound
ORIENTATION_TOL = 0.02  # [rad]


@pytest.fixture(scope="module")
def start(arm, draw_field, sshape_demos):
    """Joint angles with the pen on the first demonstration's start."""
    report = reach(arm, draw_field.position_field.to_world(sshape_demos[0].start), draw_field.goal_quaternion)
    assert report.converged, report.message
    return report.q[-1]


def _assert_limits_every_tick(report):
    limits = report.limits
    assert np.all(report.q >= limits.lower - 1e-12) and np.all(report.q <= limits.upper + 1e-12)
    assert np.all(np.abs(report.qdot) <= limits.velocity + 1e-12)
    assert report.limit_violations(atol=0.0) == []


def _assert_final_pose(report):
    assert report.converged, report.message
    assert report.final_position_error < POSITION_TOL
    assert report.final_orientation_error < ORIENTATION_TOL
    # The report's last row agrees with the stated errors (they are not copied from elsewhere).
    assert np.isclose(np.linalg.norm(report.position[-1] - report.goal_position[-1]), report.final_position_error)


def test_playback_converges_within_limits(arm, draw_field, start):
    """The drawing reaches its goal; positions and velocities are within limits at every tick."""
    report = play(arm, draw_field, start)
    _assert_limits_every_tick(report)
    _assert_final_pose(report)
    assert len(report.t) > 100  # it did draw, not start at the goal


def test_push_of_10_cm_is_recovered_without_replanning(arm, draw_field, start):
    """A 10 cm push mid-motion: the gripper moves 10 cm, and still converges within limits."""
    report = play(arm, draw_field, start, events=[Push(1.5, gripper_displacement=[0.0, 0.06, 0.08])])
    i = int(round(1.5 / report.dt))
    jump = np.linalg.norm(report.position[i] - report.position[i - 1])
    assert jump > 0.09  # the displacement happened (minus one tick's motion)
    _assert_limits_every_tick(report)
    _assert_final_pose(report)


def test_goal_change_mid_motion_is_followed(arm, draw_field, start):
    """The goal moves mid-motion: the gripper ends at the new goal, not the old one."""
    new_goal = draw_field.goal_position + [0.04, -0.04, 0.0]
    report = play(arm, draw_field, start, events=[GoalChange(1.5, position=new_goal)])
    np.testing.assert_allclose(report.goal_position[-1], new_goal)
    assert np.linalg.norm(report.position[-1] - draw_field.goal_position) > 0.05
    _assert_limits_every_tick(report)
    _assert_final_pose(report)


def test_joint_push_and_orientation_goal_change(arm, draw_field, start):
    """A joint-space push and a new held orientation are handled too."""
    from cdsp.spaces import quaternion as quat

    turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.2]), draw_field.goal_quaternion)
    events = [Push(1.0, joint_displacement=[0.0, 0.1, 0.0, -0.1, 0.0, 0.1, 0.0]), GoalChange(2.0, quaternion=turned)]
    report = play(arm, draw_field, start, events=events)
    assert quat.distance(report.goal_quaternion[-1], turned) < 1e-12
    _assert_limits_every_tick(report)
    _assert_final_pose(report)


def test_unreachable_goal_ends_with_a_message_and_limits_kept(arm):
    """A goal 2 m away: the run stops with a clear status and message; no limit is broken."""
    report = reach(arm, [2.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0])
    assert report.status in ("unreachable", "singular")
    assert "from the goal" in report.message and "m" in report.message
    assert report.duration < 20.0  # it gave up; it did not run to the time limit
    _assert_limits_every_tick(report)


def test_goal_behind_the_joint_limits_names_the_joint(arm):
    """A goal the wrist cannot turn to ends as unreachable and names a joint at its limit."""
    report = reach(arm, [0.9, -0.45, -0.05], [0.0, 1.0, 0.0, 0.0])
    assert report.status == "unreachable", report.message
    assert "joints at their limits: right_" in report.message
    _assert_limits_every_tick(report)


def test_report_arrays_are_read_only_and_aligned(arm, draw_field, start):
    """Every per-tick array has one row per tick and cannot be written to."""
    report = play(arm, draw_field, start, duration=0.5)
    n = len(report.t)
    for name in ("q", "qdot", "position", "quaternion", "goal_position", "twist", "achieved_twist", "sigma_min", "tick_seconds"):
        array = getattr(report, name)
        assert len(array) == n
        with pytest.raises(ValueError):
            array.flat[0] = 1.0
    assert report.status == "timeout" and "time allowed" in report.message
    np.testing.assert_allclose(report.q[1:], report.q[:-1] + report.dt * report.qdot[:-1])


@pytest.mark.parametrize(
    ("make", "message"),
    [(lambda: Push(1.0), "exactly one"), (lambda: Push(1.0, gripper_displacement=[0.1, 0.0]), r"shape \(3,\)"),
     (lambda: GoalChange(1.0), "position"), (lambda: GoalChange(1.0, quaternion=[1.0, 1.0, 0.0, 0.0]), "not unit")],
)  # fmt: skip
def test_bad_events_are_refused(make, message):
    """Malformed pushes and goal changes raise a CdspError that says what is wrong."""
    from cdsp.exceptions import CdspError

    with pytest.raises(CdspError, match=message):
        make()


def test_bad_start_or_dt_is_refused(arm, draw_field):
    """A start outside the limits or a non-positive dt raises ParameterError."""
    with pytest.raises(ParameterError, match="outside the joint limits"):
        play(arm, draw_field, np.full(7, 3.0))
    with pytest.raises(ParameterError, match="positive"):
        play(arm, draw_field, dt=0.0)


def test_a_position_primitive_alone_is_refused_with_what_to_do(arm, sshape_demos, draw_field):
    """play with a bare 2-D (or 3-D) position model: a ParameterError saying what the robot needs (was an AttributeError)."""
    planar = draw_field.position_field
    for field, dim in ((planar.primitive, "2-D"), (planar, "3-D")):
        with pytest.raises(ParameterError, match=f"got a {dim} position field") as error:
            play(arm, field, duration=0.1)
        assert "3-D position model in metres" in str(error.value) and "HeldOrientation" in str(error.value)
    with pytest.raises(ParameterError, match="BaxterArm"):
        play("right", draw_field, duration=0.1)


@pytest.fixture(scope="module")
def planar_sd_field(arm, spiral2d):
    """A cdsp-sd spiral (certified on about +-0.13 m around its goal) drawn on the draw demo's table."""
    import cdsp
    from robots.demos.draw import TABLE_AXES, TABLE_CENTER, pen_quaternion
    from robots.fields import HeldOrientation, PlanarField

    model = cdsp.fit(spiral2d, method="cdsp-sd", n_components=3, refine_samples=100, refine_iterations=15,
                     sd_options={"check_per_axis": 60, "pool_points": 2048})  # fmt: skip
    plane = PlanarField(model, np.array(TABLE_CENTER), np.array(TABLE_AXES), scale=3e-4)
    field = HeldOrientation(plane, pen_quaternion(arm))
    start = reach(arm, plane.to_world(spiral2d[0].start), field.goal_quaternion)
    assert start.converged, start.message
    return field, start.q[-1]


def test_a_push_out_of_the_certified_region_warns(arm, planar_sd_field):
    """A cdsp-sd field: a run inside its region is silent; a push out of it warns and is recorded."""
    import warnings

    from cdsp.exceptions import RegionWarning

    field, q0 = planar_sd_field
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegionWarning)
        inside = play(arm, field, q0)
    assert inside.converged and not inside.left_certified_region
    with pytest.warns(RegionWarning, match=r"left it at t=0.50 s \(t=0.50 s: push"):
        pushed = play(arm, field, q0, events=[Push(0.5, gripper_displacement=[0.0, 0.2, 0.0])])
    assert pushed.left_certified_region
    outside = np.flatnonzero(pushed.outside_certified_region)
    assert outside[0] == 50  # the push's tick
    # the record agrees with the primitive's own test of the plane coordinates
    plane = field.position_field
    np.testing.assert_array_equal(~plane.primitive.in_certified_region(plane.to_plane(pushed.position)),
                                  pushed.outside_certified_region)  # fmt: skip
