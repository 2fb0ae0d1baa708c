"""Tests of cdsp.learn.fitting: certified fits, baselines, determinism, refusals."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp import (
    CertificateError,
    DemonstrationError,
    FitError,
    ParameterError,
    SolverError,
)
from cdsp.certificates.contraction import lmi_max_eigenvalue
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


# --------------------------------------------------------------------- runaway solves, the baseline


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

    real = fit_module.solve_problem
    calls = []

    def first_capped(problem, x0, parameters, **kwargs):
        result = real(problem, x0, parameters, **kwargs)
        calls.append(1)
        return dataclasses.replace(result, status="Maximum_Iterations_Exceeded") if len(calls) <= 2 else result

    monkeypatch.setattr(fit_module, "solve_problem", first_capped)  # the solve and its restart
    primitive = cdsp.fit(spiral2d, n_components=(3, 4), refine=False)
    assert primitive.n_components == 4
    (failed,) = [s for s in primitive.info["stages"] if s.get("error")]
    assert failed["n_components"] == 3 and failed["status"] == "Maximum_Iterations_Exceeded"


def test_an_unconverged_polish_skips_the_joint_candidate(spiral2d, monkeypatch):
    """The joint problem's final solve (the polish) must converge too, else its candidate is skipped."""
    import dataclasses

    real = fit_module.solve_problem

    def polish_capped(problem, x0, parameters, **kwargs):
        result = real(problem, x0, parameters, **kwargs)
        polishing = problem.name.startswith("regression") and any(s == "joint" for s in seen)
        seen.append(problem.name.split()[0])
        return dataclasses.replace(result, status="Maximum_Iterations_Exceeded") if polishing else result

    seen: list[str] = []
    monkeypatch.setattr(fit_module, "solve_problem", polish_capped)
    primitive = cdsp.fit(spiral2d, n_components=3, refine_samples=100, refine_iterations=5)
    (joint,) = [s for s in primitive.info["stages"] if s["problem"] == "joint"]
    assert joint["polish_status"] == "Maximum_Iterations_Exceeded" and "polish" in joint["error"]
    assert primitive.info["selected"] == "regression K=3"


def test_a_stalled_solve_is_restarted_from_consistent_slacks(spiral2d, monkeypatch):
    """A regression solve that reaches its cap is restarted once from its (A, M) with fresh slacks; the restart's result counts."""
    import dataclasses

    real = fit_module.solve_problem
    statuses = []

    def first_capped(problem, x0, parameters, **kwargs):
        result = real(problem, x0, parameters, **kwargs)
        if not statuses:
            result = dataclasses.replace(result, status="Maximum_Iterations_Exceeded")
        statuses.append(result.status)
        return result

    monkeypatch.setattr(fit_module, "solve_problem", first_capped)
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
    real = fit_module._scaled_field
    calls = []

    def first_refused(mixture, a, **kwargs):
        calls.append(mixture.n_components)
        if len(calls) == 1:
            raise CertificateError("metric nearly singular", status="test", worst_eigenvalue=-1e-3)
        return real(mixture, a, **kwargs)

    monkeypatch.setattr(fit_module, "_scaled_field", first_refused)
    primitive = cdsp.fit(spiral2d, n_components=(3, 4), refine=False)
    assert primitive.n_components == 4 and primitive.certified
    (refused,) = [s for s in primitive.info["stages"] if "certificate check" in s.get("refused", "")]
    assert refused["n_components"] == 3


def test_baseline_is_the_best_linear_field():
    """The baseline's error is that of -c z with c by least squares (0 when the data is exactly linear)."""
    rng = np.random.default_rng(0)
    z = rng.normal(size=(50, 2))
    assert fit_module.baseline_velocity_mse(z, -2.5 * z) == pytest.approx(0.0, abs=1e-12)
    v = -1.5 * z + rng.normal(size=(50, 2))
    errors = [np.mean(np.sum((v + c * z) ** 2, axis=1)) for c in np.linspace(0.0, 3.0, 301)]
    assert fit_module.baseline_velocity_mse(z, v) <= min(errors)
    assert fit_module.baseline_velocity_mse(z, z) == pytest.approx(np.mean(np.sum(z**2, axis=1)))  # c >= 0: the zero field


def test_a_certified_fit_worse_than_the_linear_baseline_is_refused(spiral2d):
    """gamma = 30 on the spiral: the LMIs hold, but the field fits the velocities worse than -c (x - x*)."""
    with pytest.raises(FitError, match="gamma") as info:
        cdsp.fit(spiral2d, n_components=3, refine=False, gamma=30.0)
    assert info.value.velocity_error > info.value.baseline_error > 0


def test_a_good_fit_records_the_baseline(spiral2d):
    """The default fit beats the baseline by far and records both errors."""
    p = cdsp.fit(spiral2d, **FAST)
    assert p.info["velocity_mse_scaled"] < 0.1 * p.info["baseline_velocity_mse_scaled"]


# --------------------------------------------------------------------- long recordings


def _resampled(demos, factor):
    """The same motions sampled ``factor`` times as densely."""
    out = []
    for demo in demos:
        t = np.linspace(demo.t[0], demo.t[-1], (demo.n_samples - 1) * factor + 1)
        x = np.column_stack([np.interp(t, demo.t, demo.x[:, i]) for i in range(demo.dim)])
        out.append(cdsp.Demonstration.from_positions(t, x, goal=demo.goal))
    return out


class _CountingField:
    """A field that counts its evaluations (calls and states)."""

    def __init__(self, field):
        self.field, self.calls, self.states = field, 0, 0

    def velocity(self, z):
        self.calls += 1
        self.states += len(z)
        return self.field.velocity(z)


def test_scoring_takes_a_fixed_number_of_steps_at_any_sample_rate(spiral2d):
    """Scoring a candidate evaluates the field as often for a 100x denser recording (SCORING_POINTS - 1 steps)."""
    p = cdsp.fit(spiral2d, **FAST)
    counts, scores = [], []
    for factor in (10, 100):  # 1991 and 19901 samples per demonstration, both above SCORING_POINTS
        demos = _resampled(spiral2d, factor)
        paths, dts = fit_module._scoring_paths(demos, p.goal, p.length_scale, p.time_scale)
        assert [len(path) for path in paths] == [fit_module.SCORING_POINTS] * len(demos)
        field = _CountingField(fit_module._scaled_field(p.mixture, p.a, metric=p.metric, gamma=p.gamma))
        scores.append(fit_module._reproduction_sea(field, paths, dts))
        counts.append((field.calls, field.states))
    assert counts[0] == counts[1] == (fit_module.SCORING_POINTS - 1, (fit_module.SCORING_POINTS - 1) * len(spiral2d))
    assert scores[0] == pytest.approx(scores[1], rel=1e-3)


def test_a_long_recording_is_subsampled_and_scored_on_bounded_points(spiral2d, monkeypatch):
    """A fit of 10x denser demonstrations uses at most MAX_FIT_SAMPLES each and scores on SCORING_POINTS."""
    monkeypatch.setattr(fit_module, "MAX_FIT_SAMPLES", 500)
    scored = []
    real = fit_module._reproduction_sea

    def spy(field, z_demos, dts):
        scored.append([len(z) for z in z_demos])
        return real(field, z_demos, dts)

    monkeypatch.setattr(fit_module, "_reproduction_sea", spy)
    p = cdsp.fit(_resampled(spiral2d, 10), **FAST)
    assert p.info["n_samples"] == 3 * 1991 and p.info["n_fit_samples"] == 3 * 500
    assert scored and all(lengths == [fit_module.SCORING_POINTS] * 3 for lengths in scored)


def test_progress_lines_go_to_the_callback(spiral2d, capsys):
    """progress= gets one line per stage (nothing printed); without it and verbose the fit is silent."""
    lines: list[str] = []
    cdsp.fit(spiral2d, progress=lines.append, **FAST)
    assert any("K=3 (1/1)" in line for line in lines) and any("selected" in line for line in lines)
    cdsp.fit(spiral2d, **FAST)
    assert capsys.readouterr().err == ""


# --------------------------------------------------------------------- determinism


TIMING_FIELDS = frozenset({"seconds", "fit_s", "solve_s"})


def _saved_without_timings(model, path) -> str:
    """The saved model file's JSON with every timing field (TIMING_FIELDS, at any depth) removed."""
    import json

    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in TIMING_FIELDS}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    cdsp.save(model, path)
    return json.dumps(strip(json.loads(path.read_text())), sort_keys=True)


def _busy(stop):
    """Keep a core busy with numpy (BLAS) work until ``stop`` is set."""
    rng = np.random.default_rng(0)
    m = rng.normal(size=(300, 300))
    while not stop.is_set():
        m = np.tanh(m @ m.T / 300.0)


def test_a_fit_is_identical_on_a_busy_machine_and_with_other_blas_threads(spiral2d, tmp_path):
    """Same seed: the same model file (apart from timing fields) with a busy numpy thread and 2 BLAS threads."""
    import threading

    from threadpoolctl import threadpool_limits

    quiet = _saved_without_timings(cdsp.fit(spiral2d, seed=1, **FAST), tmp_path / "quiet.json")
    stop = threading.Event()
    worker = threading.Thread(target=_busy, args=(stop,), daemon=True)
    worker.start()
    try:
        with threadpool_limits(limits=2):
            busy = _saved_without_timings(cdsp.fit(spiral2d, seed=1, **FAST), tmp_path / "busy.json")
    finally:
        stop.set()
        worker.join()
    assert busy == quiet


# --------------------------------------------------------------------- argument checks


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"n_components": 2.5}, "n_components"),
        ({"n_components": "auto"}, "n_components"),
        ({"n_components": []}, "n_components"),
        ({"n_components": (3, 0)}, "n_components"),
        ({"n_components": True}, "n_components"),
        ({"n_components": None}, "n_components"),
        ({"method": ["cdsp"]}, "method"),
        ({"gamma": "1"}, "gamma"),
        ({"gamma": True}, "gamma"),
        ({"gamma": -1.0}, "gamma"),
        ({"gamma": float("inf")}, "gamma"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"refine": "yes"}, "refine"),
        ({"refine_samples": 0}, "refine_samples"),
        ({"refine_iterations": 2.5}, "refine_iterations"),
        ({"em_samples": None}, "em_samples"),
        ({"margin": -1e-3}, "margin"),
        ({"ridge": float("nan")}, "ridge"),
        ({"max_iter": 0}, "max_iter"),
        ({"align_goals": 1}, "align_goals"),
        ({"verbose": "no"}, "verbose"),
        ({"progress": "stderr"}, "progress"),
    ],
)
def test_every_argument_is_checked(spiral2d, kwargs, name):
    """A bad argument of cdsp.fit is a ParameterError that names it and what it accepts, never a TypeError."""
    with pytest.raises(ParameterError, match=f"^{name} must be"):
        cdsp.fit(spiral2d, **kwargs)
