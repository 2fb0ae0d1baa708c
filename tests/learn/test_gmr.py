"""Tests of cdsp.learn.gmr: the unconstrained baseline method."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp import FitError


def test_gmr_has_no_certificate(spiral2d):
    """The unconstrained baseline reports no LMI eigenvalue."""
    p = cdsp.fit(spiral2d, method="gmr", n_components=3)
    assert p.certified_margin is None and not p.certified


def test_gmr_is_the_regression_of_the_joint_mixture(spiral2d):
    """The gmr model's A_k, b_k are those of EM's joint mixture on the scaled data (same K, same seed)."""
    from cdsp.learn.em import fit_joint_mixture
    from cdsp.learn.training_data import TrainingData, even_subsample

    p = cdsp.fit(spiral2d, method="gmr", n_components=3, seed=4)
    data = TrainingData.from_demonstrations(spiral2d)
    index = even_subsample(len(data.z), 1000)
    a, b = fit_joint_mixture(data.z[index], data.v[index], 3, seed=4).regression()
    np.testing.assert_array_equal(p.a, a)
    np.testing.assert_array_equal(p.b, b)
    assert p.info["solver_status"] == "none (unconstrained GMR)"


def test_gmr_worse_than_the_baseline_is_refused(spiral2d, monkeypatch):
    """A GMR field that fits the velocities worse than -c (x - x*) for every K is a FitError."""
    from cdsp.learn import gmr

    monkeypatch.setattr(gmr, "velocity_mse", lambda field, z, v: np.inf)
    with pytest.raises(FitError, match="gmr fit is refused"):
        cdsp.fit(spiral2d, method="gmr", n_components=(2, 3))

