"""Tests of cdsp.learn.constant_metric (cdsp, seds): certified fits, skipped candidates, refusals."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp import CertificateError, FitError, SolverError
from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.learn.constant_metric import candidate, search
from cdsp.learn.constant_metric import solve as solving
from cdsp.primitives.position import PositionPrimitive
from tests.conftest import spiral_demonstrations

FAST = dict(n_components=3, refine_samples=100, refine_iterations=15)


@pytest.mark.parametrize("method", ["cdsp", "seds"])
def test_certified_fit_has_negative_lmi_eigenvalue(spiral2d, method):
    """cdsp and seds fits pass the LMI check and record what produced them."""
    p = cdsp.fit(spiral2d, method=method, **FAST)
    assert p.certified_margin < 0
    assert lmi_max_eigenvalue(p.a, p.metric, p.gamma) == pytest.approx(p.certified_margin)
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


def test_bic_choice_of_components(spiral2d):
    """n_components='bic' picks a K from the BIC range."""
    p = cdsp.fit(spiral2d, n_components="bic", refine=False)
    assert 3 <= p.n_components <= 10


def test_broken_inequality_is_refused(spiral2d, monkeypatch):
    """A solver answer that violates an LMI never becomes a model: CertificateError with data."""
    real = search.solve_regression

    def broken(*args, **kwargs):
        result, a, metric, factor = real(*args, **kwargs)
        a = a.copy()
        a[0] = -a[0]  # an unstable component: A_0^T M + M A_0 + gamma M is no longer <= 0
        return result, a, metric, factor

    monkeypatch.setattr(search, "solve_regression", broken)
    with pytest.raises(CertificateError) as info:
        cdsp.fit(spiral2d, **FAST)
    assert info.value.worst_eigenvalue > 0
    assert info.value.status
    assert "refused" in str(info.value)


def test_solver_failure_is_reported(spiral2d, monkeypatch):
    """An IPOPT failure surfaces as SolverError carrying the status."""
    from cdsp.learn.constant_metric.ipopt import SolveResult

    def failing(problem, x0, parameters, **kwargs):
        return SolveResult(x0, 0.0, 1.0, "Restoration_Failed", 7, 0.0, False)

    monkeypatch.setattr(solving, "solve_problem", failing)
    with pytest.raises(SolverError) as info:
        cdsp.fit(spiral2d, **FAST)
    assert info.value.status == "Restoration_Failed" and info.value.iterations == 7


def test_one_failing_candidate_does_not_lose_the_others(spiral2d, monkeypatch):
    """IPOPT failing for one K skips that candidate (recorded in info); the others still fit."""
    from cdsp.learn.constant_metric.ipopt import SolveResult

    real = solving.solve_problem
    calls = []

    def first_fails(problem, x0, parameters, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            return SolveResult(x0, 0.0, 1.0, "Error_In_Step_Computation", 3, 0.0, False)
        return real(problem, x0, parameters, **kwargs)

    monkeypatch.setattr(solving, "solve_problem", first_fails)
    primitive = cdsp.fit(spiral2d, n_components=(3, 4), refine=False)
    assert primitive.certified_margin < 0 and primitive.n_components == 4
    failed = [s for s in primitive.info["stages"] if s.get("error")]
    assert len(failed) == 1 and failed[0]["status"] == "Error_In_Step_Computation"


def test_refinement_never_returns_an_uncertified_model(spiral2d):
    """Every stage recorded as accepted-or-not, and the returned model is certified."""
    p = cdsp.fit(spiral2d, n_components=(3, 4), refine_samples=100, refine_iterations=5)
    assert p.certified_margin < 0
    problems = [s["problem"] for s in p.info["stages"]]
    assert problems.count("regression") == 2 and "joint" in problems


def test_a_solve_stopped_at_its_iteration_cap_is_refused(spiral2d):
    """A regression problem that ends Maximum_Iterations_Exceeded is no model: SolverError naming the options."""
    with pytest.raises(SolverError) as info:
        cdsp.fit(spiral2d, n_components=3, refine=False, max_iter=3)
    # the solve and its one consistent restart, 3 iterations each
    assert info.value.status == "Maximum_Iterations_Exceeded" and info.value.iterations == 6
    assert "K=3" in str(info.value) and "gamma" in str(info.value) and "max_iter" in str(info.value)


def test_a_huge_rate_is_refused_as_an_unsolved_fit(spiral2d):
    """gamma = 1e6 (the command line's --gamma 1e6): IPOPT runs away, the fit says so and names gamma."""
    with pytest.raises(SolverError, match="smaller gamma") as info:
        cdsp.fit(spiral2d, gamma=1e6, **FAST)
    assert info.value.status == "Maximum_Iterations_Exceeded"


def test_an_unconverged_candidate_is_skipped_and_recorded(spiral2d, monkeypatch):
    """One K whose solve stops at the iteration cap is skipped (recorded in info); the others compete."""
    import dataclasses

    real = solving.solve_problem
    calls = []

    def first_capped(problem, x0, parameters, **kwargs):
        result = real(problem, x0, parameters, **kwargs)
        calls.append(1)
        return dataclasses.replace(result, status="Maximum_Iterations_Exceeded") if len(calls) <= 2 else result

    monkeypatch.setattr(solving, "solve_problem", first_capped)  # the solve and its restart
    primitive = cdsp.fit(spiral2d, n_components=(3, 4), refine=False)
    assert primitive.n_components == 4
    (failed,) = [s for s in primitive.info["stages"] if s.get("error")]
    assert failed["n_components"] == 3 and failed["status"] == "Maximum_Iterations_Exceeded"


def test_an_unconverged_polish_skips_the_joint_candidate(spiral2d, monkeypatch):
    """The joint problem's final solve (the polish) must converge too, else its candidate is skipped."""
    import dataclasses

    real = solving.solve_problem

    def polish_capped(problem, x0, parameters, **kwargs):
        result = real(problem, x0, parameters, **kwargs)
        polishing = problem.name.startswith("regression") and any(s == "joint" for s in seen)
        seen.append(problem.name.split()[0])
        return dataclasses.replace(result, status="Maximum_Iterations_Exceeded") if polishing else result

    seen: list[str] = []
    monkeypatch.setattr(solving, "solve_problem", polish_capped)
    primitive = cdsp.fit(spiral2d, n_components=3, refine_samples=100, refine_iterations=5)
    (joint,) = [s for s in primitive.info["stages"] if s["problem"] == "joint"]
    assert joint["polish_status"] == "Maximum_Iterations_Exceeded" and "polish" in joint["error"]
    assert primitive.info["selected"] == "regression K=3"


def test_a_stalled_solve_is_restarted_from_consistent_slacks(spiral2d, monkeypatch):
    """A regression solve that reaches its cap is restarted once from its (A, M) with fresh slacks; the restart's result counts."""
    import dataclasses

    real = solving.solve_problem
    statuses = []

    def first_capped(problem, x0, parameters, **kwargs):
        result = real(problem, x0, parameters, **kwargs)
        if not statuses:
            result = dataclasses.replace(result, status="Maximum_Iterations_Exceeded")
        statuses.append(result.status)
        return result

    monkeypatch.setattr(solving, "solve_problem", first_capped)
    primitive = cdsp.fit(spiral2d, n_components=3, refine=False)
    assert statuses[:2] == ["Maximum_Iterations_Exceeded", "Solve_Succeeded"]
    assert primitive.info["selected"] == "regression K=3" and primitive.certified


def test_a_degenerate_tangent_problem_converges_after_the_restart():
    """Straight rotations onto the goal (the CLI's pose test): IPOPT stalls 3e-5 infeasible, the restart converges."""
    t = np.linspace(0, 2, 80)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 2.0)
    demos = [cdsp.Demonstration.from_positions(t, (1.0 - s)[:, None] * np.array([0.3 + 0.1 * i, -0.2, 0.4])) for i in range(3)]
    primitive = cdsp.fit(demos, n_components=2, refine=False)
    assert primitive.certified


def test_a_candidate_the_certificate_check_refuses_is_skipped(spiral2d, monkeypatch):
    """max eig < 0 is not enough: a candidate the whole check refuses (e.g. a nearly singular M) is skipped, not fatal."""
    real = candidate.certificate_refusal
    calls = []

    def first_refused(mixture, *args):
        calls.append(mixture.n_components)
        if len(calls) == 1:
            return "metric nearly singular"
        return real(mixture, *args)

    monkeypatch.setattr(candidate, "certificate_refusal", first_refused)
    primitive = cdsp.fit(spiral2d, n_components=(3, 4), refine=False)
    assert primitive.n_components == 4 and primitive.certified
    (refused,) = [s for s in primitive.info["stages"] if "certificate check" in s.get("refused", "")]
    assert refused["n_components"] == 3


def test_a_certified_fit_worse_than_the_linear_baseline_is_refused(spiral2d):
    """gamma = 30 on the spiral: the LMIs hold, but the field fits the velocities worse than -c (x - x*)."""
    with pytest.raises(FitError, match="gamma") as info:
        cdsp.fit(spiral2d, n_components=3, refine=False, gamma=30.0)
    assert info.value.velocity_error > info.value.baseline_error > 0


def test_a_good_fit_records_the_baseline(spiral2d):
    """The default fit beats the baseline by far and records both errors."""
    p = cdsp.fit(spiral2d, **FAST)
    assert p.info["velocity_mse_scaled"] < 0.1 * p.info["baseline_velocity_mse_scaled"]


def test_the_certificate_refusal_is_the_primitives_check():
    """certificate_refusal passes a certified candidate and names what the primitive's check refuses."""
    p = cdsp.fit(spiral_demonstrations(2), **FAST)
    assert candidate.certificate_refusal(p.mixture, p.a, p.metric, p.gamma, "cdsp") is None
    refusal = candidate.certificate_refusal(p.mixture, -p.a, p.metric, p.gamma, "cdsp")
    with pytest.raises(CertificateError) as info:
        PositionPrimitive(goal=np.zeros(2), length_scale=1.0, time_scale=1.0, mixture=p.mixture, a=-p.a,
                          metric=p.metric, gamma=p.gamma)  # fmt: skip
    assert refusal == str(info.value)


def test_the_feasible_start_satisfies_the_lmis_for_the_identity():
    """EM's A_k shifted by feasible_start satisfy A^T + A + (gamma + margin) I < 0, and contracting ones stay put."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 2, 2)) * 3
    shifted = solving.feasible_start(a, 1.0, 1e-4)
    assert lmi_max_eigenvalue(shifted, np.eye(2), 1.0) < -1e-4
    contracting = np.repeat(-5.0 * np.eye(2)[None], 2, axis=0)
    np.testing.assert_array_equal(solving.feasible_start(contracting, 1.0, 1e-4), contracting)

