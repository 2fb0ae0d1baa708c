"""Tests of method "cdsp-sd": the state-dependent metric's problem, fit, check, region and model."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest

import cdsp
from cdsp.certificates.contraction import (
    pointwise_condition_matrices,
    pointwise_max_eigenvalues,
    responsibilities_and_gradients,
)
from cdsp.certificates.region import DEFAULT_REGION_MARGIN, Box
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import (
    CertificateError,
    ModelFileError,
    ParameterError,
    RegionWarning,
)
from cdsp.learn import fitting as fit_module
from cdsp.learn import problem as problems
from cdsp.learn import state_dependent
from cdsp.primitives.state_dependent import StateDependentPrimitive

FAST = dict(n_components=3, refine_samples=100, refine_iterations=10)
SD_FAST = dict(demo_points=40, region_points=32, spare_points=16, pool_points=256, check_per_axis=40,
               max_iter=30, n_bases=1, alternations=0)  # fmt: skip


@pytest.fixture(scope="module")
def sd_model(spiral2d):
    return cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)


@pytest.mark.parametrize("dim", [2, 3])
def test_problem_constraints_bound_the_pointwise_minors(dim):
    """Each aggregated constraint is >= the largest negated principal minor of its group's C_i."""
    rng = np.random.default_rng(0)
    k, n, group = 3, 24, 8
    mixture = GaussianMixture(rng.dirichlet(np.ones(k)), rng.normal(size=(k, dim)),
                              np.array([np.eye(dim) * 0.5] * k))  # fmt: skip
    weights = state_dependent.metric_mixture(mixture, 0.3)
    z, a = rng.normal(size=(n, dim)), rng.normal(size=(k, dim, dim))
    metrics = np.array([np.eye(dim) * s for s in (1.0, 1.5, 0.5)])
    built = problems.state_dependent_problem(k, k, dim, n, group, per_component=False)
    w, grad_w = responsibilities_and_gradients(weights, z)
    p = built.parameters.pack({"z": z.T, "h": mixture.responsibilities(z).T, "w": w.T,
                               "grad_w": np.transpose(grad_w, (2, 1, 0)), "gram": np.eye(k * dim),
                               "cross": np.zeros((k * dim, dim)), "gamma": 1.0, "margin": 0.1, "ridge": 0.0,
                               "smoothing": 0.0, "sharpness": 50.0, "active": np.ones((k, n)),
                               "allowance": np.zeros(n // group)})  # fmt: skip
    x = built.variables.pack({"a": a, "metric_factors": problems.factors_from_metrics(metrics)})
    g = np.asarray(ca.Function("g", [built.nlp["x"], built.nlp["p"]], [built.nlp["g"]])(x, p)).ravel()
    c = -pointwise_condition_matrices(z, mixture, a, weights, metrics, 1.0) - 0.1 * np.eye(dim)
    for i, start in enumerate(range(0, n, group)):
        block = c[start : start + group]
        minors = [block[:, j, j] for j in range(dim)]
        minors += [block[:, r, r] * block[:, s, s] - block[:, r, s] ** 2 for r in range(dim) for s in range(r + 1, dim)]
        if dim == 3:
            minors.append(np.linalg.det(block))
        worst = np.max(-np.concatenate(minors))
        assert worst - 1e-12 <= g[i] <= worst + np.log(len(minors) * group) / 50.0 + 1e-12
    assert g[-1] == pytest.approx(np.trace(metrics, axis1=1, axis2=2).sum() - k * dim)


def test_cdsp_sd_fit_is_certified_on_its_region(sd_model, spiral2d):
    """fit(method='cdsp-sd') returns a verified StateDependentPrimitive with the region in info."""
    p = sd_model
    assert isinstance(p, StateDependentPrimitive) and p.method == "cdsp-sd" and p.certified
    assert p.certified_margin < 0 and p.lmi_max_eig() == p.certified_margin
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
    options = state_dependent.StateDependentOptions.from_value(SD_FAST).resolved(2)
    box = p.certified_region.box.scaled(p.goal, p.length_scale)
    z = np.vstack([(d.x - p.goal) / p.length_scale for d in spiral2d])
    fixed, pool = state_dependent.training_states(z, box, options, seed=0)
    grid = box.grid(options.check_per_axis)
    seen = np.vstack([fixed, pool])
    nearest = np.min(np.linalg.norm(grid[:, None, :] - seen[None, :, :], axis=2))
    assert nearest > 1e-9
    check = p.verify()
    assert check["n_checked"] == 1600 and check["margin"] == pytest.approx(p.certified_margin)


def test_a_model_failing_the_check_is_refused(spiral2d, monkeypatch):
    """A state-dependent solution that violates the condition on the check grid is never selected."""
    real = state_dependent.solve_candidate

    def broken(*args, **kwargs):
        a, weights, metrics, record = real(*args, **kwargs)
        return -a, weights, metrics, record  # every component unstable: the dense check must fail

    monkeypatch.setattr(state_dependent, "solve_candidate", broken)
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_FAST, **FAST)
    (stage,) = [s for s in p.info["stages"] if s["problem"] == "state-dependent"]
    assert stage["refused"] and stage["margin"] > 0
    assert p.info["selected"].endswith("(constant M)") and p.info["n_refused"] == 1
    assert p.certified_margin < 0


def test_no_certified_candidate_raises(spiral2d, monkeypatch):
    """When no candidate passes, cdsp-sd raises CertificateError and returns no model."""
    real = fit_module._solve_regression

    def broken(*args, **kwargs):
        result, a, metric, factor = real(*args, **kwargs)
        return result, -a, metric, factor

    monkeypatch.setattr(fit_module, "_solve_regression", broken)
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
    import json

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
    import json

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
    options = dict(SD_FAST, check_per_axis=16, region_points=48)
    p = cdsp.fit(spiral3d, method="cdsp-sd", sd_options=options, **FAST)
    assert p.dim == 3 and p.certified_margin < 0 and p.info["n_checked"] == 16**3
    starts = p.sample_certified_region(20, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegionWarning)
        run = p.rollout(starts, dt=0.005, n_steps=3000, tol=1e-3)
    assert run.converged, run.final_distance


def _problem_values(dim, k, n, group, active, allowance, rng):
    mixture = GaussianMixture(rng.dirichlet(np.ones(k)), rng.normal(size=(k, dim)),
                              np.array([np.eye(dim) * 0.5] * k))  # fmt: skip
    weights = state_dependent.metric_mixture(mixture, 0.3)
    z, a = rng.normal(size=(n, dim)), rng.normal(size=(k, dim, dim))
    metrics = np.array([np.eye(dim) * s for s in (1.0, 1.5, 0.5)])
    w, grad_w = responsibilities_and_gradients(weights, z)
    values = {"z": z.T, "h": mixture.responsibilities(z).T, "w": w.T, "grad_w": np.transpose(grad_w, (2, 1, 0)),
              "gram": np.eye(k * dim), "cross": np.zeros((k * dim, dim)), "gamma": 1.0, "margin": 0.1, "ridge": 0.0,
              "smoothing": 0.0, "sharpness": 50.0, "active": active, "allowance": allowance}  # fmt: skip
    return values, {"a": a, "metric_factors": problems.factors_from_metrics(metrics)}


def test_active_only_constraints_ignore_inactive_components():
    """With active_only, a component marked inactive at every state no longer binds; all active equals per-component."""
    k, n, group, dim = 3, 16, 8, 2
    every = problems.state_dependent_problem(k, k, dim, n, group, per_component=True)
    masked = problems.state_dependent_problem(k, k, dim, n, group, per_component=True, active_only=True)
    g_of = {b: ca.Function("g", [b.nlp["x"], b.nlp["p"]], [b.nlp["g"]]) for b in (every, masked)}
    ones = np.ones((k, n))
    values, x = _problem_values(dim, k, n, group, ones, np.zeros(n // group), np.random.default_rng(4))
    g_all = np.asarray(g_of[every](every.variables.pack(x), every.parameters.pack(values))).ravel()
    g_on = np.asarray(g_of[masked](masked.variables.pack(x), masked.parameters.pack(values))).ravel()
    np.testing.assert_allclose(g_on, g_all, rtol=1e-12)
    values["active"] = np.zeros((k, n))
    g_off = np.asarray(g_of[masked](masked.variables.pack(x), masked.parameters.pack(values))).ravel()
    assert np.all(g_off[:-1] < -100) and np.all(g_all[:-1] > -100)
    values["active"], values["allowance"] = ones, np.array([0.5, 2.0])
    g_relaxed = np.asarray(g_of[masked](masked.variables.pack(x), masked.parameters.pack(values))).ravel()
    np.testing.assert_allclose(g_relaxed[:-1], g_all[:-1] - [0.5, 2.0], rtol=1e-12)


def test_corrective_samples_pull_back_onto_the_demonstrations():
    """Perturbed states get the demonstrated velocity minus gain x perturbation; deterministic; off when spread is 0."""
    rng = np.random.default_rng(5)
    z, v = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    options = state_dependent.StateDependentOptions(correction_gain=4.0, correction_spread=0.1, correction_copies=2)
    zc, vc = state_dependent.corrective_samples(z, v, options, seed=3)
    assert zc.shape == vc.shape == (90, 2)
    np.testing.assert_array_equal(zc[:30], z)
    delta = zc[30:] - np.tile(z, (2, 1))
    np.testing.assert_allclose(vc[30:], np.tile(v, (2, 1)) - 4.0 * delta)
    assert 0.05 < delta.std() < 0.2
    np.testing.assert_array_equal(state_dependent.corrective_samples(z, v, options, seed=3)[0], zc)
    off = state_dependent.StateDependentOptions(correction_spread=0.0)
    assert state_dependent.corrective_samples(z, v, off, seed=3)[0] is z


def test_demonstration_starts_lie_in_the_certified_region(sd_model, spiral2d):
    """With the default region every training demonstration's start is certified (sublevel inside the box)."""
    starts = np.array([d.x[0] for d in spiral2d])
    assert np.all(sd_model.in_certified_region(starts))


def test_bad_blends_are_refused(spiral2d):
    """Blend fractions outside (0, 1) get a ParameterError."""
    with pytest.raises(ParameterError, match="blends"):
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options={"blends": (0.5, 1.0)}, **FAST)


SD_CONVEX = dict(demo_points=40, region_points=32, spare_points=16, check_per_axis=40, n_bases=0, alternations=30,
                 max_solves=6, pool_points=1024)  # fmt: skip


def _without_timings(model, path) -> str:
    """The saved model's JSON without its timing fields ("seconds", "fit_s", "solve_s" at any depth)."""
    import json

    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in ("seconds", "fit_s", "solve_s")}
        return [strip(v) for v in value] if isinstance(value, list) else value

    cdsp.save(model, path)
    return json.dumps(strip(json.loads(path.read_text())), sort_keys=True)


def test_the_convex_scheme_is_limited_by_solves_not_by_time(spiral2d, monkeypatch, tmp_path):
    """A machine 10x slower (a clock that runs 1 s per look) gets the same cdsp-sd model, byte for byte."""
    import itertools

    idle = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    clock = itertools.count(0.0, 1.0)
    monkeypatch.setattr(state_dependent, "_now", lambda: next(clock))
    slow = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    (stage,) = [s for s in slow.info["stages"] if s["problem"] == "convex sequential"]
    assert stage["iterations"] == SD_CONVEX["max_solves"]
    assert _without_timings(slow, tmp_path / "slow.json") == _without_timings(idle, tmp_path / "idle.json")


def test_the_convex_schemes_safety_stop_is_an_error(spiral2d, monkeypatch):
    """Past convex_seconds the fit is refused with a SolverError naming the option, not cut short silently."""
    import itertools

    clock = itertools.count(0.0, 1000.0)
    monkeypatch.setattr(state_dependent, "_now", lambda: next(clock))
    with pytest.raises(cdsp.SolverError, match="convex_seconds") as info:
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    assert info.value.status == "Maximum_WallTime_Exceeded"


@pytest.mark.parametrize(
    "options, name",
    [
        ({"demo_points": 2.5}, "demo_points"),
        ({"demo_points": "40"}, "demo_points"),
        ({"rounds": True}, "rounds"),
        ({"spare_points": -1}, "spare_points"),
        ({"max_seconds": 0.0}, "max_seconds"),
        ({"convex_seconds": float("nan")}, "convex_seconds"),
        ({"metric_bandwidth": "wide"}, "metric_bandwidth"),
        ({"per_component": "yes"}, "per_component"),
        ({"blends": "0.5"}, "blends"),
        ({"blends": (0.5, None)}, "blends"),
        ({"background_rate": 0.25}, "background_rate"),
    ],
)
def test_every_state_dependent_option_is_checked(spiral2d, options, name):
    """A badly typed or out-of-range option is a ParameterError naming it, before any solving."""
    with pytest.raises(ParameterError, match=f"option {name} must be"):
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options=options, **FAST)
