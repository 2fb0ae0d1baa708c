"""Tests of cdsp.learn.constant_metric.shooting: the trajectory problem refits A_k and M to the reproductions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import cdsp
from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.learn.constant_metric.candidate import Candidate
from cdsp.learn.constant_metric.fit import refit_primitive
from cdsp.learn.constant_metric.shooting import refit_trajectories, shooting_targets
from cdsp.learn.options import ConstantMetricOptions
from cdsp.learn.scoring import MixtureField, data_reproduction_sea, reproduction_sea
from cdsp.learn.training_data import ScoringFrame, TrainingData
from tests.learn.test_warp_fit import bent_demonstrations

OPTIONS = ConstantMetricOptions(gamma=1.0, margin=1e-4, ridge=1e-6, max_iter=500, refine=False, refine_samples=100,
                                refine_iterations=10, trajectory_weight=10.0, trajectory_nodes=20,
                                trajectory_substeps=4, trajectory_iterations=60)  # fmt: skip


@pytest.fixture(scope="module")
def curl():
    demos = bent_demonstrations()
    return demos, TrainingData.from_demonstrations(demos), cdsp.fit(demos, n_components=3, refine=False)


def test_the_nodes_follow_each_path_at_even_instants(curl):
    _, data, _ = curl
    first, is_first, targets, dt = shooting_targets(data, 10)
    assert first.shape == targets.shape == (2, 30) and dt.shape == (30,)
    assert np.flatnonzero(is_first).tolist() == [0, 10, 20]
    for p, path in enumerate(data.paths):
        assert np.allclose(first[:, 10 * p], path[0]) and np.allclose(targets[:, 10 * p + 9], path[-1])
        # ten intervals span the path's duration in scaled time
        assert dt[10 * p : 10 * (p + 1)].sum() == pytest.approx(data.dts[p] * (len(path) - 1))


def test_the_refit_reproduces_better_keeps_the_mixture_and_is_certified(curl):
    _, data, plain = curl
    base = Candidate("plain", plain.mixture, plain.a, plain.metric, lmi_max_eigenvalue(plain.a, plain.metric, 1.0), "", 0)
    base.score(data, 1.0, "cdsp")
    cand, entry = refit_trajectories(base, data, True, OPTIONS)
    assert cand is not None and entry["n_nodes"] == 60 and "error" not in entry
    assert cand.mixture is plain.mixture
    assert lmi_max_eigenvalue(cand.a, cand.metric, 1.0) <= -1e-4 * (1 - 1e-6)
    cand.score(data, 1.0, "cdsp")
    assert cand.certifiable and cand.reproduction_sea < 0.8 * base.reproduction_sea


def test_refit_primitive_returns_a_checked_model_or_none(curl):
    demos, data, plain = curl
    logged = []
    refit = refit_primitive(plain, data, OPTIONS, "cdsp", logged.append)
    assert refit is not None and refit.certified and refit.info["selected"].startswith("trajectory")
    assert refit.info["lmi_max_eig"] == pytest.approx(refit.certified_margin)
    assert "trajectory problem" in logged[-1]
    for demo in demos:
        assert refit.rollout(demo.x[0], demo.mean_dt, 5 * demo.n_samples).final_distance < 0.1
    # no iteration allowed past the start: nothing better than the plain field, so no model
    again = refit_primitive(plain, data, dataclasses.replace(OPTIONS, trajectory_iterations=1, trajectory_weight=1e-9),
                            "cdsp", logged.append)  # fmt: skip
    assert again is None and "the plain field only" in logged[-1]


def test_data_mapped_elsewhere_is_scored_where_it_came_from(curl):
    _, data, plain = curl
    field = MixtureField(plain.mixture, plain.a)
    assert data_reproduction_sea(field, data) == reproduction_sea(field, data.paths, data.dts)
    # scored against the paths it came from, through the map back: a shift by one unit costs its area
    shifted = dataclasses.replace(data, scored_in=ScoringFrame(lambda y: y + 1.0, list(data.paths)))
    assert data_reproduction_sea(field, shifted) > 10 * data_reproduction_sea(field, data)


@pytest.mark.parametrize("options, match", [
    ({"trajectory_weight": -1.0}, r"warp option trajectory_weight must be a finite number >= 0"),
    ({"trajectory_nodes": 0}, r"warp option trajectory_nodes must be a positive integer"),
    ({"trajectory_substeps": 1.5}, r"warp option trajectory_substeps must be a positive integer"),
    ({"trajectory_iterations": 0}, r"warp option trajectory_iterations"),
])  # fmt: skip
def test_bad_trajectory_options_are_refused_before_fitting(options, match):
    with pytest.raises(cdsp.exceptions.ParameterError, match=match):
        cdsp.fit(bent_demonstrations(), method="cdsp-warp", warp_options=options)


def test_cdsp_traj_is_cdsp_with_the_trajectory_problem_among_its_candidates(curl):
    demos, data, plain = curl
    model = cdsp.fit(demos, method="cdsp-traj", n_components=3, refine=False)
    assert model.method == "cdsp-traj" and model.certified
    stages = [s["problem"] for s in model.info["stages"]]
    assert stages.count("trajectory") == 1 and "trajectory" not in [s["problem"] for s in plain.info["stages"]]
    assert model.info["selected"].startswith("trajectory")
    assert model.info["reproduction_sea_scaled"] < plain.info["reproduction_sea_scaled"]
    assert model.info["hyper_parameters"]["trajectory_weight"] == 10.0 and "trajectory_weight" not in plain.info["hyper_parameters"]
