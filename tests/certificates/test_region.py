"""Tests of cdsp.certificates.region: the region box, its validation, samples and the certified region."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.certificates.region import Box, CertifiedRegion, resolve_region
from cdsp.exceptions import ParameterError


def test_box_validation_messages():
    """Empty, non-finite and mis-shaped boxes are refused with a message naming the problem."""
    with pytest.raises(ParameterError, match=r"empty region box: upper\[1\] = 1 is not above lower\[1\] = 2"):
        Box([0.0, 2.0], [1.0, 1.0])
    with pytest.raises(ParameterError, match="finite"):
        Box([0.0, -np.inf], [1.0, 1.0])
    with pytest.raises(ParameterError, match="same shape"):
        Box([0.0, 0.0], [1.0, 1.0, 1.0])
    with pytest.raises(ParameterError, match=r"\(d, 2\)"):
        Box.from_value([1.0, 2.0, 3.0])


def test_box_from_rows_and_contains():
    """A (d, 2) array of [low, high] rows makes a box; contains works for one and many states."""
    box = Box.from_value([[-1.0, 1.0], [0.0, 2.0]])
    assert box.contains([0.0, 1.0]) is True
    np.testing.assert_array_equal(box.contains(np.array([[0.0, 1.0], [2.0, 1.0]])), [True, False])
    assert box.volume == pytest.approx(4.0)


def test_grid_boundary_and_sample_cover_the_box():
    """Grid cell centres, face points and Sobol samples lie in the box; samples are deterministic."""
    box = Box([0.0, -1.0, 2.0], [1.0, 1.0, 3.0])
    grid = box.grid(5)
    assert grid.shape == (125, 3) and np.all(box.contains(grid))
    faces = box.boundary(4)
    assert faces.shape == (6 * 16, 3) and np.all(box.contains(faces))
    on_face = np.isclose(faces, box.lower) | np.isclose(faces, box.upper)
    assert np.all(on_face.any(axis=1))
    np.testing.assert_array_equal(box.sample(64, seed=3), box.sample(64, seed=3))
    assert not np.array_equal(box.sample(64, seed=3), box.sample(64, seed=4))


def test_default_region_is_the_enlarged_bounding_box():
    """The default box is the bounding box of the samples and the goal, enlarged per side."""
    points = np.array([[0.0, 0.0], [10.0, 20.0]])
    box = resolve_region(None, points, goal=np.array([5.0, 5.0]), margin=0.1)
    np.testing.assert_allclose(box.lower, [-1.0, -2.0])
    np.testing.assert_allclose(box.upper, [11.0, 22.0])


def test_region_must_contain_the_goal():
    """A user box whose interior misses the goal is refused, naming the box and the goal."""
    points = np.zeros((3, 2))
    with pytest.raises(ParameterError, match=r"does not contain the goal \[5.0, 0.0\]"):
        resolve_region([[-1.0, 1.0], [-1.0, 1.0]], points, goal=np.array([5.0, 0.0]))
    with pytest.raises(ParameterError, match="on its boundary|interior"):
        resolve_region([[0.0, 1.0], [-1.0, 1.0]], points, goal=np.array([0.0, 0.0]))
    with pytest.raises(ParameterError, match="dimension 3"):
        resolve_region([[-1.0, 1.0]] * 3, points, goal=np.zeros(2))


def test_certified_region_moves_with_the_goal_and_round_trips():
    """with_goal translates the box; to_dict/from_dict round-trips."""
    region = CertifiedRegion(Box([-1.0, -1.0], [2.0, 1.0]), np.zeros(2), 0.5, -0.1, 20, 0.05)
    moved = region.with_goal(np.array([3.0, 4.0]))
    np.testing.assert_allclose(moved.box.lower, [2.0, 3.0])
    assert moved.n_checked == 400
    back = CertifiedRegion.from_dict(moved.to_dict())
    np.testing.assert_array_equal(back.box.upper, moved.box.upper)
    assert (back.level, back.margin, back.per_axis) == (0.5, -0.1, 20)


def test_a_global_region_round_trips_with_a_null_level():
    """scope 'global': level inf in memory, null in the file; a box region keeps its level; bad scopes are refused."""
    box = Box([-1.0, -1.0], [1.0, 1.0])
    region = CertifiedRegion(box=box, goal=np.zeros(2), level=3.0, margin=-0.1, per_axis=16, lipschitz_margin=-0.1,
                             scope="global")  # fmt: skip
    assert region.is_global and region.level == np.inf and "global" in region.describe()
    stored = region.to_dict()
    assert stored["scope"] == "global" and stored["level"] is None
    again = CertifiedRegion.from_dict(stored)
    assert again.is_global and again.with_goal(np.ones(2)).is_global
    boxed = CertifiedRegion.from_dict({**stored, "scope": "box", "level": 2.0})
    assert not boxed.is_global and boxed.level == 2.0 and "V(x) <= 2" in boxed.describe()
    old_file = {k: v for k, v in stored.items() if k != "scope"}  # written before scopes: a box region
    assert CertifiedRegion.from_dict({**old_file, "level": 2.0}).scope == "box"
    with pytest.raises(ParameterError, match="numeric level"):
        CertifiedRegion.from_dict({**stored, "scope": "box"})
    with pytest.raises(ParameterError, match="scope 'everywhere'"):
        CertifiedRegion.from_dict({**stored, "scope": "everywhere"})
    with pytest.raises(ParameterError, match="scope 'x'"):
        CertifiedRegion(box=box, goal=np.zeros(2), level=1.0, margin=-0.1, per_axis=16, lipschitz_margin=-0.1, scope="x")
