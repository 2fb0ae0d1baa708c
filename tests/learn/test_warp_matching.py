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
