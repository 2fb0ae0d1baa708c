"""PoseDemonstration validation, sign continuity and the common-goal check of poses."""

import numpy as np
import pytest

from cdsp.data.pose_demonstration import (
    PoseDemonstration,
    check_common_goal_pose,
    mean_quaternion,
)
from cdsp.exceptions import DemonstrationError
from cdsp.spaces import quaternion as quat


def pose_demo(goal_q=quat.IDENTITY, n=50, seed=0, label=""):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, n)
    s = t / t[-1]
    position = np.outer(1 - s, rng.normal(size=3)) + np.array([0.5, 0.0, 0.2])
    e = np.outer(1 - s, rng.normal(size=3))
    q = quat.multiply(goal_q, quat.from_rotation_vector(e))
    return PoseDemonstration(t, position, q, label=label)


def test_arrays_are_read_only_and_sign_continuous():
    demo = pose_demo()
    flipped = demo.quaternion * np.where(np.arange(50) % 2, -1.0, 1.0)[:, None]
    again = PoseDemonstration(demo.t, demo.position, flipped)
    assert np.all(np.einsum("ij,ij->i", again.quaternion[1:], again.quaternion[:-1]) > 0)
    with pytest.raises(ValueError):
        again.position[0, 0] = 1.0
    np.testing.assert_allclose(demo.tangent_vectors()[-1], 0.0, atol=1e-15)
    assert demo.position_demonstration().dim == 3


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda t, p, q: (t, p, q * 1.1), "not unit"),
        (lambda t, p, q: (t, p, q[:, :3]), "shape"),
        (lambda t, p, q: (t[::-1], p, q), "increasing"),
        (lambda t, p, q: (t, p[:, :2], q), r"rec.csv: expected position of shape \(n, 3\), got \(50, 2\)"),
        (lambda t, p, q: (t, np.c_[p, p[:, :1]], q), r"expected position of shape \(n, 3\), got \(50, 4\)"),
        (lambda t, p, q: (t[:-1], p, q), r"expected t of shape \(50,\) to match position \(50, 3\)"),
        (lambda t, p, q: (t, np.where(np.arange(50)[:, None] == 3, np.nan, p), q), "position contains NaN at sample 3"),
        (lambda t, p, q: (t, np.where(np.arange(50)[:, None] == 7, 1e300, p), q), "position contains 1e[+]300 at sample 7"),
    ],
)
def test_bad_input_is_refused(change, match):
    demo = pose_demo(label="rec.csv")
    t, p, q = change(np.array(demo.t), np.array(demo.position), np.array(demo.quaternion))
    with pytest.raises(DemonstrationError, match=match):
        PoseDemonstration(t, p, q, label="rec.csv")


def test_normalising_is_an_explicit_opt_in():
    demo = pose_demo()
    scaled = 2.0 * np.array(demo.quaternion)
    with pytest.raises(DemonstrationError, match="normalize=True"):
        PoseDemonstration(demo.t, demo.position, scaled)
    fixed = PoseDemonstration.from_arrays(demo.t, demo.position, scaled, normalize=True)
    np.testing.assert_allclose(fixed.quaternion, demo.quaternion)


def test_goals_must_agree_unless_aligned():
    goal_a = quat.IDENTITY
    goal_b = quat.from_rotation_vector([0.0, 0.0, 0.2])
    demos = [pose_demo(goal_a, seed=1), pose_demo(goal_b, seed=2)]
    with pytest.raises(DemonstrationError, match="different orientations") as info:
        check_common_goal_pose(demos)
    assert info.value.index in (0, 1)
    aligned = check_common_goal_pose(demos, align=True)
    assert quat.distance(aligned[0].goal_quaternion, aligned[1].goal_quaternion) < 1e-12
    np.testing.assert_allclose(aligned[0].goal_position, aligned[1].goal_position, atol=1e-12)
    assert check_common_goal_pose(aligned) == aligned


def test_mean_quaternion_ignores_sign():
    q = quat.from_rotation_vector(np.array([[0.1, 0, 0], [-0.1, 0, 0]]))
    mean = mean_quaternion(np.stack([q[0], -q[1]]))
    np.testing.assert_allclose(mean, quat.IDENTITY, atol=1e-12)


def test_alignment_follows_the_one_rule_of_goal_alignment():
    """Aligning final orientations 0.6 rad apart (0.3 from the mean) is within the default 0.35 rad;
    1.0 rad apart is refused naming max_goal_angle (the old check aligned any spread), and allowed when
    raised; a position spread above 10 % of the motion is refused naming max_goal_spread."""
    demos = [pose_demo(quat.from_rotation_vector([0.0, 0.0, a]), seed=s) for a, s in ((-0.3, 1), (0.3, 2))]
    assert len(check_common_goal_pose(demos, align=True)) == 2
    far = [pose_demo(quat.from_rotation_vector([0.0, 0.0, a]), seed=s) for a, s in ((-0.5, 1), (0.5, 2))]
    with pytest.raises(DemonstrationError, match=r"orientation goal spread 0.5 rad is above the alignment limit 0.35 rad .*max_goal_angle \(cdsp fit --max-goal-angle"):
        check_common_goal_pose(far, align=True)
    assert len(check_common_goal_pose(far, align=True, max_goal_angle=0.6)) == 2
    moved = PoseDemonstration(demos[1].t, demos[1].position + [0.5, 0.0, 0.0], demos[1].quaternion)
    with pytest.raises(DemonstrationError, match=r"goal spread 0.25 .* Raise max_goal_spread"):
        check_common_goal_pose([demos[0], moved], align=True)


def test_pose_velocities_are_the_positions_own():
    """A pose demonstration stores no velocities: its position part differentiates the positions, so
    it always passes the velocity check (nothing the user gives can contradict them)."""
    from cdsp.data.demonstration import velocity_mismatch

    position = pose_demo(n=200).position_demonstration()
    assert velocity_mismatch(position.t, position.x, position.xdot)[0] < 1e-3
