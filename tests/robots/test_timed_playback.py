"""One primitive, one clock: the control tick steps the same timed primitive as ``rollout``.

The tick asks for the twist that takes the measured pose to where the primitive's rollout
goes in one step from it (``PosePrimitive.stepper``: the time law's phase advanced by the
tick, restarted by pushes and goal changes as in a rollout). The tests check it three ways on
pick_and_place (fast fit, 9 s runs at 100 Hz, plain / 10 cm push / goal change at 1.5 s):

1. every tick's twist is the rollout step from that tick's measured pose (a second stepper fed
   the recorded poses and events gives the recorded twists, to 1e-9);
2. the IK's tracking error, the distance between where a tick asked the gripper to go and where
   it went (damping, joint velocity limits, the joint-space Euler step): at most 1 mm per tick
   (measured worst 0.03 / 0.01 / 0.86 mm, the last where the rollout itself asks for 1.1 m/s
   after the goal change and the joint velocity limits clip it), summed over a run 1.3-3.6 mm;
3. the gripper path against the offline rollout from the same start, same dt, same events
   (time-aligned): tolerance 4 mm and 0.02 rad, measured worst 2.3 / 1.5 / 2.7 mm and
   0.0003 / 0.0007 / 0.012 rad. The per-tick misses are not corrected towards the rollout (each
   tick starts from the measured pose, as after a push), so the path differs by what the
   primitive itself makes of them: its rollouts separate for a while (partial contraction;
   a 1 mm displacement at 0.5 s moves its position part's rollout up to 23 mm, 58 mm
   without the time law) and then converge. The untimed field (``timed=False``) is 74-173 mm
   and 1.3-1.4 rad away from the same rollouts.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.fields import HeldOrientation, PlanarField, tick_stepper
from robots.playback import GoalChange, Push, play, reach

DT = 0.01
EVENT_TICK = 150
#: The tests' tolerances: the IK's tracking error per tick [m], the path's distance to the rollout [m], [rad].
TRACKING_TOL = 1e-3
POSITION_TOL = 4e-3
ANGLE_TOL = 0.02


@pytest.fixture(scope="module")
def pick_and_place(arm, fast_fit):
    demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
    primitive = fit_pose(demos, **fast_fit)
    assert primitive.position.time_law is not None and primitive.orientation.time_law is not None
    assert primitive.orientation.time_law.coupled
    start = reach(arm, demos[0].start_position, demos[0].start_quaternion)
    assert start.converged, start.message
    return primitive, start.q[-1]


def _events(primitive, event):
    turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.1]), primitive.goal_quaternion)
    return {
        "plain": [],
        "push": [Push(EVENT_TICK * DT, gripper_displacement=[0.0, 0.06, 0.08])],
        "goal_change": [GoalChange(EVENT_TICK * DT, position=primitive.goal_position + [-0.03, -0.04, 0.0], quaternion=turned)],
    }[event]


def _rollout_events(arm, report, events):
    """The playback's events as a rollout's: the push the arm actually made (position and rotation), the goal changes."""
    pushes, changes = {}, {}
    for k in report.push_ticks:
        before_p, before_q = arm.forward_kinematics(report.q[k - 1] + DT * report.qdot[k - 1])
        turn = quat.to_rotation_vector(quat.multiply(report.quaternion[k], quat.conjugate(before_q)))
        pushes[k] = (report.position[k] - before_p, turn)
    for event in events:
        if isinstance(event, GoalChange):
            changes[EVENT_TICK] = (event.position, event.quaternion)
    return pushes, changes


def _replayed(primitive, report, events):
    """A second stepper fed the playback's measured poses and events: per tick, the twist and the pose it asks for."""
    stepper = primitive.stepper(report.position[0], report.quaternion[0], DT)
    changes = {round(event.time / DT): event for event in events if isinstance(event, GoalChange)}
    twists, asked = [], []
    for k in range(len(report.t)):
        p, q = report.position[k], report.quaternion[k]
        if k in report.push_ticks:
            stepper.push(p, q)
        if k in changes:
            stepper.change_goal(p, q, changes[k].position, changes[k].quaternion)
        v, omega = stepper.twist(p, q)
        twists.append(np.concatenate([v, omega]))
        asked.append(p + DT * v)
    return np.array(twists), np.array(asked)


@pytest.mark.parametrize("event", ["plain", "push", "goal_change"])
def test_a_playback_follows_the_rollout_of_the_same_timed_primitive(arm, pick_and_place, event):
    primitive, q0 = pick_and_place
    events = _events(primitive, event)
    report = play(arm, primitive, q0, dt=DT, duration=9.0, events=events, stop_when_converged=False)
    assert report.timed and report.converged, report.message
    # 1. each tick evaluated the rollout's step from the measured pose
    twists, asked = _replayed(primitive, report, events)
    np.testing.assert_allclose(report.twist, twists, rtol=0, atol=1e-9)
    # 2. the IK's tracking error: where a tick asked the gripper to go, where it went (push ticks excluded)
    miss = np.linalg.norm(report.position[1:] - asked[:-1], axis=1)
    miss[[k - 1 for k in report.push_ticks]] = 0.0
    assert miss.max() <= TRACKING_TOL
    # 3. the gripper path against the offline rollout, same start, dt and events
    pushes, changes = _rollout_events(arm, report, events)
    assert len(pushes) == (event == "push")
    rollout = primitive.rollout(report.position[0], report.quaternion[0], DT, len(report.t) - 1, pushes=pushes,
                                goal_changes=changes)  # fmt: skip
    position_gap = float(np.linalg.norm(report.position - rollout.position, axis=1).max())
    angle_gap = float(np.max(quat.distance(report.quaternion, rollout.quaternion)))
    print(f"{event}: IK tracking error per tick at most {1e3 * miss.max():.3f} mm, summed {1e3 * miss.sum():.2f} mm; "
          f"worst distance to the rollout {1e3 * position_gap:.2f} mm, {angle_gap:.4f} rad")  # fmt: skip
    assert position_gap <= POSITION_TOL and angle_gap <= ANGLE_TOL
    # the untimed field, on the same arm from the same start, is far from the rollout: the test tells them apart
    untimed = play(arm, primitive, q0, dt=DT, duration=9.0, events=events, stop_when_converged=False, timed=False)
    assert not untimed.timed
    n = min(len(untimed.t), len(rollout.t))
    assert np.linalg.norm(untimed.position[:n] - rollout.position[:n], axis=1).max() > 20 * position_gap


def test_the_stepper_takes_the_rollouts_steps(pick_and_place):
    """Fed its own poses, restarted at the events' steps, the stepper is the rollout (to rounding)."""
    primitive, _ = pick_and_place
    p0, q0 = primitive.goal_position + [0.05, -0.1, 0.08], quat.multiply(quat.from_rotation_vector([0.3, -0.2, 0.1]),
                                                                         primitive.goal_quaternion)  # fmt: skip
    push = (np.array([0.0, 0.03, 0.04]), np.array([0.05, 0.0, -0.05]))
    goal = (primitive.goal_position + [-0.03, -0.04, 0.0], quat.multiply(quat.from_rotation_vector([0, 0, 0.1]), primitive.goal_quaternion))
    for pushes, changes in (({}, {}), ({EVENT_TICK: push}, {}), ({}, {EVENT_TICK: goal}), ({}, {EVENT_TICK: (None, goal[1])})):
        rollout = primitive.rollout(p0, q0, DT, 700, pushes=pushes, goal_changes=changes)
        stepper = primitive.stepper(p0, q0, DT)
        p, q = p0, q0
        positions, quaternions = [p], [q]
        for i in range(700):
            if i in pushes:
                p, q = p + pushes[i][0], quat.multiply(quat.from_rotation_vector(pushes[i][1]), q)
                stepper.push(p, q)
                positions[-1], quaternions[-1] = p, q
            if i in changes:
                stepper.change_goal(p, q, *changes[i])
            p, q = stepper.advance(p, q)
            positions.append(p)
            quaternions.append(q)
        np.testing.assert_allclose(np.array(positions), rollout.position, rtol=0, atol=1e-12)
        assert np.max(quat.distance(np.array(quaternions), rollout.quaternion)) < 1e-9
        assert stepper.steps == 700


def test_the_twist_takes_the_pose_to_the_rollouts_next_pose(pick_and_place):
    """twist = ((x+ - x) / dt, 2 log(q+ conj(q)) / dt) with (x+, q+) the rollout's next pose."""
    primitive, _ = pick_and_place
    p0, q0 = primitive.goal_position + [0.05, -0.1, 0.08], quat.multiply(quat.from_rotation_vector([0.3, -0.2, 0.1]),
                                                                         primitive.goal_quaternion)  # fmt: skip
    a, b = primitive.stepper(p0, q0, DT), primitive.stepper(p0, q0, DT)
    p, q = p0, q0
    for _ in range(300):
        v, omega = a.twist(p, q)
        p_next, q_next = b.advance(p, q)
        np.testing.assert_allclose(p + DT * v, p_next, rtol=0, atol=1e-14)
        assert quat.distance(quat.multiply(quat.from_rotation_vector(DT * omega), q), q_next) < 1e-10
        p, q = p_next, q_next


def test_a_timed_position_part_plays_as_its_rollout_in_a_held_orientation(arm, pick_and_place):
    """A 3-D position primitive with a time law, orientation held (``cdsp play`` of a position model): position = rollout."""
    primitive, q0 = pick_and_place
    start = reach(arm, arm.forward_kinematics(q0)[0], primitive.goal_quaternion, q0)  # hold the orientation it has
    assert start.converged, start.message
    field = HeldOrientation(primitive.position, primitive.goal_quaternion)
    events = [Push(EVENT_TICK * DT, gripper_displacement=[0.0, 0.06, 0.08])]
    report = play(arm, field, start.q[-1], dt=DT, duration=8.0, events=events, stop_when_converged=False)
    assert report.timed and report.converged, report.message
    k = report.push_ticks[0]
    before, _ = arm.forward_kinematics(report.q[k - 1] + DT * report.qdot[k - 1])
    rollout = primitive.position.rollout(report.position[0], DT, len(report.t) - 1, pushes={k: report.position[k] - before})
    gap = float(np.linalg.norm(report.position - rollout.x, axis=1).max())
    print(f"held orientation, push: worst distance to the position rollout {1e3 * gap:.2f} mm")
    assert gap <= POSITION_TOL


def test_a_planar_stepper_is_the_2d_rollout_on_the_plane(draw_field, sshape_demos):
    """The draw field's stepper (its 2-D primitive given a coupled time law): the 2-D rollout in plane coordinates."""
    from cdsp.learn.time_law import fit_time_law

    drawn = draw_field.position_field
    learned = drawn.primitive
    law = fit_time_law(learned, [d.x - learned.goal for d in sshape_demos], [d.t for d in sshape_demos])
    assert law.coupled
    plane = PlanarField(learned.with_time_law(law), drawn.origin, drawn.axes, scale=drawn.scale)
    start = plane.to_world(sshape_demos[0].start) + 0.01 * np.cross(plane.axes[:, 0], plane.axes[:, 1])  # 1 cm off the plane
    new_goal = plane.goal + [0.02, -0.01, 0.0]
    stepper = plane.stepper(start, DT)
    x, path = start, [start]
    for i in range(400):
        if i == EVENT_TICK:
            stepper.restart(x, new_goal)
        x = stepper.advance(x)
        path.append(x)
    path = np.array(path)
    moved = plane.with_goal(new_goal)
    rollout = plane.primitive.rollout(plane.to_plane(start), DT, 400, goal_changes={EVENT_TICK: moved.to_plane(new_goal)})
    np.testing.assert_allclose(moved.to_plane(path), rollout.x, rtol=0, atol=1e-9)
    normal = np.cross(plane.axes[:, 0], plane.axes[:, 1])
    assert abs((path[-1] - moved.origin) @ normal) < 1e-6  # pulled back onto the (moved) plane
    np.testing.assert_allclose(stepper.goal, new_goal, atol=1e-12)


def test_the_untimed_field_is_explicit(arm, pick_and_place):
    """timed=False evaluates twist(p, q) at each tick; a field without a stepper plays its twist."""
    primitive, q0 = pick_and_place
    report = play(arm, primitive, q0, dt=DT, duration=0.5, stop_when_converged=False, timed=False)
    assert not report.timed
    for i in (0, 10, 40):
        v, omega = primitive.twist(report.position[i], report.quaternion[i])
        np.testing.assert_allclose(report.twist[i], np.concatenate([v, omega]), rtol=0, atol=1e-12)
    position, quaternion = arm.forward_kinematics(arm.neutral)
    assert not reach(arm, position + [0.0, 0.0, 0.02], quaternion).timed  # the point attractor has no clock
    assert tick_stepper(object(), position, quaternion, DT) is None
