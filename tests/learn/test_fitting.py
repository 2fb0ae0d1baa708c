"""Tests of cdsp.learn.fitting: certified fits, baselines, determinism, refusals."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp import CertificateError, DemonstrationError, SolverError
from cdsp.contraction import lmi_max_eigenvalue
from cdsp.learn import fitting as fit_module
from tests.conftest import spiral_demonstrations

FAST = dict(n_components=3, refine_samples=100, refine_iterations=15)


@pytest.mark.parametrize("method", ["cdsp", "seds"])
def test_certified_fit_has_negative_lmi_eigenvalue(spiral2d, method):
    """cdsp and seds fits pass the LMI check and record what produced them."""
    p = cdsp.fit(spiral2d, method=method, **FAST)
    assert p.lmi_max_eig() < 0
    assert lmi_max_eigenvalue(p.a, p.metric, p.gamma) == pytest.approx(p.lmi_max_eig())
    assert np.all(p.b == 0)
    for key in ("solver_status", "iterations", "fit_s", "hyper_parameters", "stages"):
        assert key in p.info
    if method == "seds":
        assert np.array_equal(p.metric, np.eye(2))


def test_fit_3d_converges_from_random_starts(spiral3d):
    """A 3-D primitive brings random starts to its (non-origin) goal."""
    p = cdsp.fit(spiral3d, **FAST)
    rng = np.random.default_rng(1)
    starts = p.goal + rng.uniform(-300, 300, size=(20, 3))
    r = p.rollout(starts, dt=0.01, n_steps=3000)
    assert r.converged, r.final_distance


def test_fit_reproduces_the_demonstrations(spiral2d):
    """Reproductions from the demonstrations' starts stay close to them (a learnable field)."""
    p = cdsp.fit(spiral2d, **FAST)
    for demo in spiral2d:
        r = p.rollout(demo.x[0], demo.mean_dt, demo.n_samples - 1)
        err = np.linalg.norm(r.x - demo.x, axis=1).max()
        assert err < 10.0, err  # starts are 100 away from the goal


def test_fit_is_deterministic_for_a_seed(spiral2d):
    """Two fits with the same seed give the same model."""
    p1 = cdsp.fit(spiral2d, seed=3, **FAST)
    p2 = cdsp.fit(spiral2d, seed=3, **FAST)
    np.testing.assert_array_equal(p1.a, p2.a)
    np.testing.assert_array_equal(p1.metric, p2.metric)


def test_gmr_has_no_certificate(spiral2d):
    """The unconstrained baseline reports no LMI eigenvalue."""
    p = cdsp.fit(spiral2d, method="gmr", n_components=3)
    assert p.lmi_max_eig() is None and not p.certified


def test_bic_choice_of_components(spiral2d):
    """n_components='bic' picks a K from the BIC range."""
    p = cdsp.fit(spiral2d, n_components="bic", refine=False)
    assert 3 <= p.n_components <= 10


def test_broken_inequality_is_refused(spiral2d, monkeypatch):
    """A solver answer that violates an LMI never becomes a model: CertificateError with data."""
    real = fit_module._solve_regression

    def broken(*args, **kwargs):
        result, a, metric, factor = real(*args, **kwargs)
        a = a.copy()
        a[0] = -a[0]  # an unstable component: A_0^T M + M A_0 + gamma M is no longer <= 0
        return result, a, metric, factor

    monkeypatch.setattr(fit_module, "_solve_regression", broken)
    with pytest.raises(CertificateError) as info:
        cdsp.fit(spiral2d, **FAST)
    assert info.value.worst_eigenvalue > 0
    assert info.value.status
    assert "refused" in str(info.value)


def test_solver_failure_is_reported(spiral2d, monkeypatch):
    """An IPOPT failure surfaces as SolverError carrying the status."""
    from cdsp.learn.solve import SolveResult

    def failing(problem, x0, parameters, **kwargs):
        return SolveResult(x0, 0.0, 1.0, "Restoration_Failed", 7, 0.0, False)

    monkeypatch.setattr(fit_module, "solve_problem", failing)
    with pytest.raises(SolverError) as info:
        cdsp.fit(spiral2d, **FAST)
    assert info.value.status == "Restoration_Failed" and info.value.iterations == 7


def test_one_failing_candidate_does_not_lose_the_others(spiral2d, monkeypatch):
    """IPOPT failing for one K skips that candidate (recorded in info); the others still fit."""
    from cdsp.learn.solve import SolveResult

    real = fit_module.solve_problem
    calls = []

    def first_fails(problem, x0, parameters, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            return SolveResult(x0, 0.0, 1.0, "Error_In_Step_Computation", 3, 0.0, False)
        return real(problem, x0, parameters, **kwargs)

    monkeypatch.setattr(fit_module, "solve_problem", first_fails)
    primitive = cdsp.fit(spiral2d, n_components=(3, 4), refine=False)
    assert primitive.lmi_max_eig() < 0 and primitive.n_components == 4
    failed = [s for s in primitive.info["stages"] if s.get("error")]
    assert len(failed) == 1 and failed[0]["status"] == "Error_In_Step_Computation"


def test_goals_that_differ_are_refused_unless_aligned():
    """Demonstrations ending at different goals: clear error, or aligned on request."""
    demos = spiral_demonstrations(2, n_demos=2)
    shifted = cdsp.Demonstration(demos[1].t, demos[1].x + 5.0, demos[1].xdot)
    with pytest.raises(DemonstrationError, match="different goals"):
        cdsp.fit([demos[0], shifted], **FAST)
    p = cdsp.fit([demos[0], shifted], align_goals=True, **FAST)
    assert np.allclose(p.goal, [2.5, 2.5])


@pytest.mark.parametrize(
    "bad, error",
    [([], DemonstrationError), ([np.zeros((3, 2))], DemonstrationError)],
)
def test_bad_demonstration_lists(bad, error):
    """Empty lists and non-Demonstration items get a clear error."""
    with pytest.raises(error):
        cdsp.fit(bad)


@pytest.mark.parametrize("kwargs", [{"method": "lpv"}, {"gamma": 0.0}, {"gamma": float("nan")}, {"n_components": 0}])
def test_bad_hyper_parameters(spiral2d, kwargs):
    """Unknown methods, non-positive rates and component counts are refused."""
    with pytest.raises(ValueError):
        cdsp.fit(spiral2d, **kwargs)


def test_refinement_never_returns_an_uncertified_model(spiral2d):
    """Every stage recorded as accepted-or-not, and the returned model is certified."""
    p = cdsp.fit(spiral2d, n_components=(3, 4), refine_samples=100, refine_iterations=5)
    assert p.lmi_max_eig() < 0
    problems = [s["problem"] for s in p.info["stages"]]
    assert problems.count("regression") == 2 and "joint" in problems
