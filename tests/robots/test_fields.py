"""Task-space fields: the planar drawing field, the held orientation, the point attractor."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from cdsp.exceptions import ParameterError
from cdsp.spaces import quaternion as quat
from robots.fields import HeldOrientation, PlanarField, PointAttractor, TaskSpaceField


def test_planar_field_maps_the_primitive_onto_the_plane(draw_field):
    """In-plane velocity is the scaled 2-D field; off the plane it pulls back along the normal."""
    plane = draw_field.position_field
    u = np.array([10.0, 20.0])  # [mm] on the plane
    on_plane = plane.to_world(u)
    expected = plane.scale * plane.axes @ plane.primitive.velocity(u)
    np.testing.assert_allclose(plane.velocity(on_plane), expected, atol=1e-12)
    normal = np.cross(plane.axes[:, 0], plane.axes[:, 1])
    lifted = on_plane + 0.01 * normal
    assert plane.velocity(lifted) @ normal == pytest.approx(-4.0 * 0.01)  # normal_gain * offset
    np.testing.assert_allclose(plane.to_plane(on_plane), u)


def test_planar_goal_change_moves_the_goal_exactly(draw_field):
    """with_goal puts the goal at the given point, shifting the plane along its normal."""
    plane = draw_field.position_field
    target = plane.goal + [0.03, -0.02, 0.05]
    moved = plane.with_goal(target)
    np.testing.assert_allclose(moved.goal, target, atol=1e-12)
    np.testing.assert_allclose(moved.velocity(target), 0.0, atol=1e-12)
    assert plane.goal[2] != moved.goal[2] and np.allclose(plane.goal, draw_field.goal_position)  # original unchanged


def test_held_orientation_turns_towards_the_held_quaternion(draw_field):
    """The angular velocity is -k times the rotation vector of the error (world frame)."""
    held = draw_field.goal_quaternion
    error = np.array([0.1, -0.05, 0.2])
    q = quat.multiply(quat.from_rotation_vector(error), held)
    _, omega = draw_field.twist(draw_field.goal_position, q)
    np.testing.assert_allclose(omega, -draw_field.gain * error, atol=1e-12)
    # Integrating it brings the orientation back.
    for _ in range(300):
        q = quat.integrate(q, draw_field.twist(draw_field.goal_position, q)[1], 0.01)
    assert quat.distance(q, held) < 1e-3


def test_point_attractor_caps_speed_and_reaches_the_pose():
    """Far away the speed is capped; the field vanishes at its goal."""
    field = PointAttractor([0.6, -0.2, 0.0], quat.IDENTITY, gain=2.0, max_speed=0.25)
    v, omega = field.twist(np.array([1.6, -0.2, 0.0]), quat.IDENTITY)
    assert np.linalg.norm(v) == pytest.approx(0.25)
    np.testing.assert_allclose(field.twist(field.goal_position, quat.IDENTITY)[0], 0.0)
    assert isinstance(field, TaskSpaceField)


def test_bad_field_arguments_are_refused(draw_field, sshape_demos):
    """Wrong dimensions or non-orthonormal axes raise ParameterError with the reason."""
    plane = draw_field.position_field
    with pytest.raises(ParameterError, match="orthonormal"):
        PlanarField(plane.primitive, [0, 0, 0], np.ones((3, 2)))
    with pytest.raises(ParameterError, match="2-D position field"):
        PlanarField(plane, [0, 0, 0], plane.axes)
    with pytest.raises(ParameterError, match="3-D position field"):
        HeldOrientation(plane.primitive, quat.IDENTITY)
    with pytest.raises(ParameterError, match="gain"):
        HeldOrientation(plane, quat.IDENTITY, gain=0.0)


def test_package_exports_resolve():
    """Every name in robots.__all__ is importable from the package (loaded lazily)."""
    for name in robots.__all__:
        assert getattr(robots, name) is not None
    with pytest.raises(AttributeError):
        robots.not_a_name  # noqa: B018


def test_certified_region_mask_is_none_for_fields_certified_everywhere(draw_field):
    """A constant-metric primitive (and a proportional attractor) has no region to leave."""
    from robots.fields import certified_region_mask

    points = np.array([draw_field.goal_position, draw_field.goal_position + 5.0])
    assert certified_region_mask(draw_field, points) is None
    assert certified_region_mask(PointAttractor(draw_field.goal_position, quat.IDENTITY), points) is None
