"""The Baxter model: URDF located in example-robot-data, one arm, frames, limits, names."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from robots.baxter import (
    ARM_JOINTS,
    BaxterArm,
    baxter_urdf_path,
    quaternion_from_rotation,
)


def test_urdf_and_meshes_found_in_installed_package():
    """The URDF is found under the cmeel prefix and its mesh folder is beside it."""
    urdf, package_dir = baxter_urdf_path()
    assert urdf.is_file() and urdf.name == "baxter.urdf"
    assert (package_dir / "example-robot-data" / "robots" / "baxter_description" / "meshes").is_dir()


def test_arm_has_seven_joints_and_documented_limits(arm):
    """The right arm has s0..w2 with the URDF limits listed in docs/design.md#the-baxter-control-tick."""
    assert arm.joint_names == tuple(f"right_{j}" for j in ARM_JOINTS)
    assert arm.model.nq == 7
    limits = arm.limits
    np.testing.assert_allclose(limits.lower, [-1.70, -2.15, -3.05, -0.05, -3.06, -1.57, -3.06], atol=0.01)
    np.testing.assert_allclose(limits.upper, [1.70, 1.05, 3.05, 2.62, 3.06, 2.09, 3.06], atol=0.01)
    np.testing.assert_allclose(limits.velocity, [1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0])
    assert np.all(limits.acceleration > 0)


def test_head_and_other_arm_are_locked(arm):
    """head_pan (nonsense URDF limits) and the left arm are not part of the right arm's model."""
    assert "head_pan" not in arm.model.names
    assert not any(name.startswith("left_") for name in arm.model.names)
    full = arm.full_configuration(arm.neutral)
    assert full.shape == (19,) and full[0] == 0.0  # head_pan at 0


def test_neutral_posture_within_limits_and_gripper_in_front(arm):
    """The untucked posture is within limits and puts the gripper in front of the robot."""
    assert arm.limits.violations(arm.neutral) == []
    position, quaternion = arm.forward_kinematics(arm.neutral)
    assert position[0] > 0.4 and position[1] < 0  # right arm: in front, to the right
    assert np.isclose(np.linalg.norm(quaternion), 1.0)


def test_left_arm_mirrors_right(arm):
    """The left arm's untucked gripper is the right one mirrored in the sagittal plane."""
    left = BaxterArm("left")
    p_right, _ = arm.forward_kinematics(arm.neutral)
    p_left, _ = left.forward_kinematics(left.neutral)
    np.testing.assert_allclose(p_left, p_right * [1, -1, 1], atol=1e-3)


def test_jacobian_matches_finite_differences(arm):
    """The LOCAL_WORLD_ALIGNED Jacobian's rows [v; omega] match finite differences of the FK."""
    from cdsp.spaces import quaternion as quat

    q = arm.neutral + 0.1
    p0, q0, jacobian = arm.pose_and_jacobian(q)
    h = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        p1, q1 = arm.forward_kinematics(q + dq)
        np.testing.assert_allclose((p1 - p0) / h, jacobian[:3, j], atol=1e-5)
        np.testing.assert_allclose(quat.angular_velocity(q0, q1, h), jacobian[3:, j], atol=1e-5)


def test_unknown_arm_lists_valid_arms():
    """A bad arm name is a ParameterError naming the valid arms."""
    with pytest.raises(ParameterError, match=r"unknown arm 'middle'; valid arms: left, right"):
        BaxterArm("middle")


def test_unknown_frame_lists_gripper_frames():
    """A bad frame name lists the gripper frames and all frames of the arm."""
    with pytest.raises(ParameterError, match=r"unknown frame 'right_hand_x'.*right_gripper, right_endpoint, right_hand"):
        BaxterArm("right", frame="right_hand_x")


def test_frame_of_the_other_arm_is_refused():
    """A frame that does not move with the controlled arm is refused."""
    with pytest.raises(ParameterError, match="unknown frame 'left_gripper' for Baxter's right arm"):
        BaxterArm("right", frame="left_gripper")


def test_configuration_outside_limits_names_the_joint(arm):
    """check_configuration names the joint that is out of its limits."""
    q = arm.neutral.copy()
    q[3] = 3.0  # e1 upper limit is 2.618
    with pytest.raises(ParameterError, match="right_e1 position"):
        arm.check_configuration(q)
    with pytest.raises(ParameterError, match="7 joint angles"):
        arm.check_configuration(np.zeros(6))


def test_limit_overrides_are_validated():
    """Velocity limits of the wrong shape or sign are refused."""
    with pytest.raises(ParameterError, match="shape"):
        BaxterArm("right", velocity_limits=[1.0, 2.0])
    with pytest.raises(ParameterError, match="positive"):
        BaxterArm("right", acceleration_limits=[-1.0] * 7)


def test_stored_posture_is_read_only(arm):
    """The neutral posture cannot be modified in place."""
    with pytest.raises(ValueError):
        arm.neutral[0] = 1.0


def test_quaternion_conversion_is_scalar_first():
    """A rotation of pi/2 about z gives (cos pi/4, 0, 0, sin pi/4) in cdsp's (w, x, y, z)."""
    rotation = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(quaternion_from_rotation(rotation), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
