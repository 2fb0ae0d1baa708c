"""Tests of cdsp.learn.warp.matching: greedy matching builds diffeomorphisms that move points onto targets."""

from __future__ import annotations

import numpy as np

from cdsp.learn.options import WarpOptions
from cdsp.learn.warp.matching import match


def test_matching_lowers_the_mismatch_with_every_step_invertible():
    t = np.linspace(0, 1, 40)[:, None]
    source = np.hstack([1 - t, 0.3 * np.sin(np.pi * t)])  # a bent path to the origin
    target = np.hstack([1 - t, 0 * t])  # its straight line
    options = WarpOptions(steps=60, margin=0.2)
    warp = match(source, target, options)
    assert 0 < warp.n_steps <= 60
    assert warp.step_margins().min() >= 0.2 - 1e-12
    before = np.sum((source - target) ** 2)
    after = np.sum((warp(source) - target) ** 2)
    assert after < 0.05 * before


def test_matched_points_need_no_warp():
    points = np.random.default_rng(0).normal(size=(20, 2))
    assert match(points, points, WarpOptions()).n_steps == 0


def test_the_warp_never_compresses_a_matched_point_below_the_floor():
    """Crossing paths sent to separate targets: unbounded, the warp folds; bounded, every singular value stays."""
    t = np.linspace(0, 1, 60)[:, None]
    first = np.hstack([1 - t, 0.4 * np.sin(2 * np.pi * t)])
    second = np.hstack([1 - t, -0.4 * np.sin(2 * np.pi * t)])  # crosses the first
    source = np.vstack([first, second])
    target = np.vstack([first + [0, 0.3], second - [0, 0.3]])
    smallest = {}
    for floor in (0.0, 0.3):
        warp = match(source, target, WarpOptions(steps=80, min_singular_value=floor))
        _, jac = warp.with_jacobian(source)
        smallest[floor] = np.linalg.svd(jac, compute_uv=False)[:, -1].min()
    assert smallest[0.3] >= 0.3
    assert smallest[0.0] < 0.3  # the bound is what kept it
