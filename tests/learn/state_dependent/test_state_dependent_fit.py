"""Tests of cdsp.learn.state_dependent.fit (method "cdsp-sd", default path): the fit, its check, region and model."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import cdsp
from cdsp.certificates.contraction import pointwise_max_eigenvalues
from cdsp.certificates.region import DEFAULT_REGION_MARGIN, Box
from cdsp.exceptions import (
    CertificateError,
    FitError,
    ModelFileError,
    ParameterError,
    RegionWarning,
)
from cdsp.learn.constant_metric import search
from cdsp.learn.options import StateDependentOptions
from cdsp.learn.state_dependent import fit as sd_fit
from cdsp.learn.state_dependent.training import training_states
from cdsp.primitives.state_dependent import StateDependentPrimitive

FAST = dict(n_components=3, refine_samples=100, refine_iterations=10)
#: The default path (convex steps) on a small problem: a few solves, a 40 x 40 check grid.
SD_FAST = dict(demo_points=40, region_points=32, spare_points=16, pool_points=1024, check_per_axis=40, max_solves=6)


@pytest.fixture(scope="module")
def sd_model(spiral2d):
    return cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)


def test_cdsp_sd_fit_is_certified_on_its_region(sd_model, spiral2d):
    """fit(method='cdsp-sd') returns a verified StateDependentPrimitive with the region in info."""
    p = sd_model
    assert isinstance(p, StateDependentPrimitive) and p.method == "cdsp-sd" and p.certified
    assert p.certified_margin < 0 and p.certified_margin == p.certified_region.margin
    for key in ("certified_margin", "lipschitz_margin", "certified_box", "certified_level", "n_checked",
                "selected", "stages", "fit_s", "state_dependent"):  # fmt: skip
        assert key in p.info
    # The default region: the demonstrations' bounding box (goal included) enlarged per side.
    x = np.vstack([d.x for d in spiral2d] + [p.goal[None]])
    size = x.max(0) - x.min(0)
    np.testing.assert_allclose(p.certified_region.box.lower, x.min(0) - DEFAULT_REGION_MARGIN * size)
    # The same interface as PositionPrimitive.
    assert p.velocity(p.goal).shape == (2,) and p.velocity(np.zeros((4, 2))).shape == (4, 2)
    assert p.metric_at(x[:3]).shape == (3, 2, 2)


def test_certificate_is_computed_on_points_the_solver_never_saw(sd_model, spiral2d):
    """The check grid shares no state with the training states or the cutting-plane pool, and repeats."""
    p = sd_model
    options = StateDependentOptions.from_value(SD_FAST).resolved(2)
    box = p.certified_region.box.scaled(p.goal, p.length_scale)
    z = np.vstack([(d.x - p.goal) / p.length_scale for d in spiral2d])
    fixed, pool = training_states(z, box, options, seed=0)
    grid = box.grid(options.check_per_axis)
    seen = np.vstack([fixed, pool])
    nearest = np.min(np.linalg.norm(grid[:, None, :] - seen[None, :, :], axis=2))
    assert nearest > 1e-9
    check = p.verify()
    assert check["n_checked"] == 1600 and check["margin"] == pytest.approx(p.certified_margin)


def test_no_certified_candidate_raises(spiral2d, monkeypatch):
    """When no candidate passes, cdsp-sd raises CertificateError and returns no model."""
    real = search.solve_regression

    def broken(*args, **kwargs):
        result, a, metric, factor = real(*args, **kwargs)
        return result, -a, metric, factor

    monkeypatch.setattr(search, "solve_regression", broken)
    with pytest.raises(CertificateError, match="refused"):
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"region": [[0.0, 0.0], [-200.0, 200.0]]}, "empty region box"),
        ({"region": [[20.0, 200.0], [-200.0, 200.0]]}, "does not contain the goal"),
        ({"region": [[-1.0, 1.0]]}, "dimension 1"),
        ({"sd_options": {"bogus": 1}}, "unknown state-dependent option"),
        ({"sd_options": {"margin": -1.0}}, "margin"),
    ],
)
def test_bad_regions_and_options_are_refused(spiral2d, kwargs, message):
    """Empty regions, regions missing the goal and bad options get a ParameterError naming them."""
    with pytest.raises(ParameterError, match=message):
        cdsp.fit(spiral2d, method="cdsp-sd", **FAST, **kwargs)


def test_region_only_for_cdsp_sd(spiral2d):
    """A region passed to another method is refused rather than ignored."""
    with pytest.raises(ParameterError, match="cdsp-sd"):
        cdsp.fit(spiral2d, method="cdsp", region=[[-1.0, 1.0], [-1.0, 1.0]], **FAST)


def test_random_starts_in_the_region_converge_without_warning(sd_model):
    """Starts drawn in the certified region converge to the goal and never leave the region."""
    p = sd_model
    starts = p.sample_certified_region(50, seed=1)
    assert np.all(p.in_certified_region(starts))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegionWarning)
        run = p.rollout(starts, dt=0.005, n_steps=3000, tol=1e-3)
    assert run.converged, run.final_distance
    v = np.array([p.generalised_squared_distance(run.x[i]) for i in range(0, len(run.x), 50)])
    assert np.all(v.max(axis=1) <= p.certified_region.level * (1 + 1e-9))


def test_rollout_outside_the_region_warns(sd_model):
    """A start outside the certified box triggers a RegionWarning that names the region."""
    p = sd_model
    far = p.certified_region.box.upper + 50.0
    with pytest.warns(RegionWarning, match="left the certified region at step 0"):
        p.rollout(far, dt=0.005, n_steps=10)


def test_with_goal_moves_the_region(sd_model):
    """with_goal translates the field and the certified region together."""
    p = sd_model
    q = p.with_goal(p.goal + [5.0, -3.0])
    np.testing.assert_allclose(q.certified_region.box.lower, p.certified_region.box.lower + [5.0, -3.0])
    x = np.array([[10.0, 4.0]])
    np.testing.assert_allclose(q.velocity(x + [5.0, -3.0]), p.velocity(x))
    assert q.in_certified_region(q.goal + [1.0, 1.0]) == p.in_certified_region(p.goal + [1.0, 1.0])


def test_save_load_round_trip_and_tampering(sd_model, tmp_path):
    """cdsp.save/load keeps a cdsp-sd model exactly; a tampered one is refused on load."""
    path = cdsp.save(sd_model, tmp_path / "sd.json")
    loaded = cdsp.load(path)
    assert isinstance(loaded, StateDependentPrimitive)
    x = np.random.default_rng(0).normal(size=(5, 2)) * 50
    np.testing.assert_array_equal(loaded.velocity(x), sd_model.velocity(x))
    np.testing.assert_array_equal(loaded.generalised_squared_distance(x), sd_model.generalised_squared_distance(x))
    document = json.loads(path.read_text())
    assert document["kind"] == "position-sd"
    document["model"]["a"][0] = (-np.asarray(document["model"]["a"][0]) * 10).tolist()
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="refused"):
        cdsp.load(path)


def test_an_enlarged_stored_region_is_refused_on_load(sd_model, tmp_path):
    """A file whose certified level was raised (a larger claimed region) is refused on load."""
    path = cdsp.save(sd_model, tmp_path / "sd.json")
    document = json.loads(path.read_text())
    region = document["model"]["region"]
    region["level"] = 10.0 * float(region["level"])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="level"):
        cdsp.load(path)


def test_pointwise_margin_matches_the_model(sd_model):
    """The recorded margin is the largest eigenvalue of the condition on the grid, recomputed here."""
    p = sd_model
    box = p.certified_region.box.scaled(p.goal, p.length_scale)
    eig = pointwise_max_eigenvalues(box.grid(40), p.mixture, p.a, p.metric_mixture, p.metrics, p.gamma)
    assert eig.max() == pytest.approx(p.certified_margin)
    assert isinstance(p.certified_region.box, Box)


def test_cdsp_sd_in_3d(spiral3d):
    """A 3-D cdsp-sd fit (as orientation primitives use) is certified and converges from region starts."""
    options = dict(SD_FAST, check_per_axis=16, region_points=48, max_solves=4)
    p = cdsp.fit(spiral3d, method="cdsp-sd", sd_options=options, **FAST)
    assert p.dim == 3 and p.certified_margin < 0 and p.info["n_checked"] == 16**3
    starts = p.sample_certified_region(20, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegionWarning)
        run = p.rollout(starts, dt=0.005, n_steps=3000, tol=1e-3)
    assert run.converged, run.final_distance


def test_demonstration_starts_lie_in_the_certified_region(sd_model, spiral2d):
    """With the default region every training demonstration's start is certified (sublevel inside the box)."""
    starts = np.array([d.x[0] for d in spiral2d])
    assert np.all(sd_model.in_certified_region(starts))


def test_a_candidate_failing_the_dense_check_is_never_selected(spiral2d, monkeypatch):
    """Constant-metric candidates that fail their check are refused (counted); a convex step is selected."""
    real = sd_fit.global_certificate

    def failing(*args, **kwargs):
        return {**real(*args, **kwargs), "margin": 1.0}  # every constant-M candidate violates its LMIs

    monkeypatch.setattr(sd_fit, "global_certificate", failing)
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)
    n_bases = sum(1 for s in p.info["stages"] if s["problem"] in ("regression", "joint") and not {"refused", "error"} & set(s))
    assert p.info["n_refused"] == n_bases >= 1
    assert p.info["selected"].startswith("convex step") and p.certified_margin < 0


def test_no_candidate_passing_the_dense_check_raises(spiral2d, monkeypatch):
    """When neither a constant-metric candidate nor a convex step passes the dense check: CertificateError, no model."""
    monkeypatch.setattr(sd_fit, "global_certificate", lambda *args, **kwargs: {"margin": 0.5})
    with pytest.raises(CertificateError, match="pointwise contraction condition") as info:
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_FAST, "convex_steps": 0}, **FAST)
    assert info.value.worst_eigenvalue == 0.5


def test_candidates_worse_than_the_baseline_are_refused(spiral2d, monkeypatch):
    """Certified on the region, but every passing candidate fits the velocities worse than -c (x - x*): FitError."""
    monkeypatch.setattr(sd_fit, "velocity_mse", lambda field, z, v: np.inf)
    with pytest.raises(FitError, match="cdsp-sd fit is refused"):
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)


def test_cdsp_sd_fit_is_deterministic_for_a_seed(sd_model, spiral2d):
    """The same seed gives the same cdsp-sd model: arrays, certified region and selection."""
    again = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)
    np.testing.assert_array_equal(again.a, sd_model.a)
    np.testing.assert_array_equal(again.metrics, sd_model.metrics)
    assert again.certified_region.level == sd_model.certified_region.level
    assert again.info["selected"] == sd_model.info["selected"]


def test_the_options_and_region_are_recorded(sd_model):
    """info records every state-dependent option (resolved) and the region box."""
    recorded = sd_model.info["hyper_parameters"]["state_dependent"]
    assert recorded == {**StateDependentOptions().__dict__, **SD_FAST}
    assert sd_model.info["hyper_parameters"]["region"] == sd_model.info["certified_box"]


@pytest.mark.parametrize("name", ["n_bases", "blends", "alternations"])
def test_retired_options_are_refused_by_fit(spiral2d, name):
    """An option of the retired IPOPT path (or the old name of convex_steps) is a ParameterError, before any solving."""
    with pytest.raises(ParameterError, match="unknown state-dependent option"):
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options={name: 1}, **FAST)


# --- the certified region holds every demonstration start ------------------------------------


def test_a_constant_metric_selection_reports_a_global_region(spiral2d):
    """With only constant-metric candidates the model's region is global: every state, every start, reported."""
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_FAST, "convex_steps": 0}, **FAST)
    region = p.certified_region
    assert region.is_global and not p.info["state_dependent"]
    assert p.info["certified_scope"] == "global" and p.info["certified_level"] is None
    assert p.info["starts_in_region"] == p.info["n_starts"] == len(spiral2d)
    assert "global" in p.info["certified_region"] and "global" in region.describe()
    # The margin is the LMIs' largest eigenvalue, and no rollout from anywhere warns.
    from cdsp.certificates.contraction import lmi_max_eigenvalue

    assert region.margin == pytest.approx(lmi_max_eigenvalue(p.a, p.metrics[0], p.gamma), rel=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegionWarning)
        p.rollout(region.box.upper + 1e3, 0.01, 10)


def test_every_demonstration_start_is_in_the_selected_region(sd_model, spiral2d):
    """The fit reports the starts inside its certified region, and that is all of them."""
    starts = np.array([d.x[0] for d in spiral2d])
    assert sd_model.info["starts_in_region"] == sd_model.info["n_starts"] == len(spiral2d)
    assert np.all(sd_model.in_certified_region(starts))
    assert sd_model.info["selection"]["state_dependent_passed"] >= sd_model.info["selection"]["state_dependent_hold_starts"]


def test_a_candidate_whose_region_misses_a_start_is_never_selected(spiral2d, monkeypatch):
    """State-dependent candidates that miss a start are refused: the global constant metric is selected."""
    real = sd_fit.starts_inside

    def missing_first(candidate, starts):
        inside = real(candidate, starts)
        if candidate.verification.get("scope") != "global":
            inside = inside.copy()
            inside[0] = False
        return inside

    monkeypatch.setattr(sd_fit, "starts_inside", missing_first)
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_FAST, "tight_region_margin": 0.0}, **FAST)
    assert p.certified_region.is_global and p.info["selected"].endswith("(constant M)")
    assert p.info["selection"]["state_dependent_hold_starts"] == 0


def test_no_candidate_holding_every_start_raises(spiral2d, monkeypatch):
    """When every candidate that passes its check misses a start: CertificateError naming the starts, no model."""
    real = sd_fit.global_certificate
    monkeypatch.setattr(sd_fit, "global_certificate", lambda *a, **k: {**real(*a, **k), "margin": 1.0})
    monkeypatch.setattr(sd_fit, "starts_inside", lambda candidate, starts: np.arange(len(starts)) != 1)
    with pytest.raises(CertificateError, match=r"contains every demonstration start.*demonstration\(s\) \[1\] start outside"):
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_FAST, "tight_region_margin": 0.0}, **FAST)


def test_the_tight_box_lies_inside_the_region_or_is_not_used():
    """The second convex pass's box: the demonstrations' box + the margin, only if inside the region and smaller."""
    from cdsp.learn.training_data import TrainingData

    t = np.linspace(0, 1, 50)
    demo = cdsp.Demonstration.from_positions(t, np.column_stack([1 - t, (1 - t) * 0.5]))
    data = TrainingData.from_demonstrations([demo])
    region = Box.around(np.vstack(data.paths + [np.zeros((1, 2))]), 2.0)
    tight = sd_fit._tight_box(data, 0.5, region)
    assert tight is not None and np.all(tight.lower >= region.lower) and np.all(tight.upper <= region.upper)
    assert sd_fit._tight_box(data, 0.0, region) is None
    assert sd_fit._tight_box(data, 3.0, region) is None  # larger than the region: not inside
