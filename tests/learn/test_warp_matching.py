"""Tests of cdsp.learn.warp.matching: greedy matching builds diffeomorphisms that move points onto targets."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.learn.options import WarpOptions
from cdsp.learn.warp.matching import match

SEARCHES = WarpOptions.SEARCHES


@pytest.mark.parametrize("search", SEARCHES)
def test_matching_lowers_the_mismatch_with_every_step_invertible(search):
    t = np.linspace(0, 1, 40)[:, None]
    source = np.hstack([1 - t, 0.3 * np.sin(np.pi * t)])  # a bent path to the origin
    target = np.hstack([1 - t, 0 * t])  # its straight line
    options = WarpOptions(steps=60, margin=0.2, search=search)
    warp = match(source, target, options)
    assert 0 < warp.n_steps <= 60
    assert warp.step_margins().min() >= 0.2 - 1e-12
    before = np.sum((source - target) ** 2)
    after = np.sum((warp(source) - target) ** 2)
    assert after < 0.05 * before


@pytest.mark.parametrize("search", SEARCHES)
def test_matched_points_need_no_warp(search):
    points = np.random.default_rng(0).normal(size=(20, 2))
    assert match(points, points, WarpOptions(search=search)).n_steps == 0


def test_pursuit_averages_residuals_that_disagree():
    """A common shift under alternating residuals: a step moving one worst point drags its neighbours its way.

    The pursuit's least-squares translation averages the residuals under its weights, so 30 steps
    leave less mismatch than 30 worst-point steps; "both" takes the better step each time.
    """
    rng = np.random.default_rng(0)
    source = rng.uniform(-1, 1, (120, 2))
    target = source + [0.15, 0.05] + 0.1 * rng.choice([-1, 1], (120, 2))
    after = {}
    for search in SEARCHES:
        warp = match(source, target, WarpOptions(steps=30, search=search))
        assert warp.step_margins().min(initial=1.0) >= 0.1 - 1e-12
        after[search] = np.sum((warp(source) - target) ** 2) / np.sum((source - target) ** 2)
    assert after["pursuit"] < 0.9 * after["worst-points"]
    assert after["both"] <= 1.01 * after["pursuit"]


@pytest.mark.parametrize("bad", [{"search": "best"}, {"pursuit_min_radius": 0.0}, {"pursuit_min_radius": 3.0}])
def test_bad_search_options_are_refused(bad):
    with pytest.raises(ParameterError, match="warp option (search|pursuit_min_radius)"):
        WarpOptions.from_value(bad)


@pytest.mark.parametrize("search", SEARCHES)
def test_the_warp_never_compresses_a_matched_point_below_the_floor(search):
    """Crossing paths sent to separate targets: unbounded, the warp folds; bounded, every singular value stays."""
    t = np.linspace(0, 1, 60)[:, None]
    first = np.hstack([1 - t, 0.4 * np.sin(2 * np.pi * t)])
    second = np.hstack([1 - t, -0.4 * np.sin(2 * np.pi * t)])  # crosses the first
    source = np.vstack([first, second])
    target = np.vstack([first + [0, 0.3], second - [0, 0.3]])
    smallest = {}
    for floor in (0.0, 0.3):
        warp = match(source, target, WarpOptions(steps=80, min_singular_value=floor, search=search))
        _, jac = warp.with_jacobian(source)
        smallest[floor] = np.linalg.svd(jac, compute_uv=False)[:, -1].min()
    assert smallest[0.3] >= 0.3
    assert smallest[0.0] < 0.3  # the bound is what kept it
