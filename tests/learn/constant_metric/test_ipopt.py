"""Tests of cdsp.learn.constant_metric.ipopt: IPOPT results and failures in cdsp's own types."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cdsp.exceptions import SolverError
from cdsp.learn.constant_metric.ipopt import solve_problem
from cdsp.learn.constant_metric.problem import BuiltProblem, Layout


def _problem(objective) -> BuiltProblem:
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    nlp = {"x": x, "p": p, "f": objective(x, p), "g": x[0] + x[1] - 1.0}
    return BuiltProblem("toy", nlp, Layout((("x", (2,)),)), Layout((("p", (1,)),)), 1)


def test_solves_an_equality_constrained_quadratic():
    """min x^2 + y^2 s.t. x + y = 1 gives (0.5, 0.5) with a success status."""
    result = solve_problem(_problem(lambda x, p: ca.sumsqr(x) * p), np.zeros(2), np.array([1.0]))
    assert result.success and result.status == "Solve_Succeeded"
    np.testing.assert_allclose(result.x, [0.5, 0.5], atol=1e-7)
    assert result.constraint_violation < 1e-8 and result.iterations > 0


def test_evaluation_failure_is_not_reported_as_success():
    """An objective that is NaN at the start never yields a successful result."""
    problem = _problem(lambda x, p: ca.sqrt(-ca.sumsqr(x) - p))
    try:
        result = solve_problem(problem, np.ones(2), np.array([1.0]))
    except SolverError as exc:
        assert exc.status
    else:
        assert not result.success


def test_the_wall_clock_safety_stop_is_an_error_not_a_result():
    """A solve stopped by its time limit raises SolverError: a slow machine never gets a shorter solve's point."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    nlp = {"x": x, "p": p, "f": p * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2, "g": x[0] + x[1] - 10.0}
    problem = BuiltProblem("rosenbrock", nlp, Layout((("x", (2,)),)), Layout((("p", (1,)),)), 1)
    assert solve_problem(problem, np.array([-1.2, 1.0]), np.array([100.0])).converged
    with pytest.raises(SolverError, match="safety time limit") as info:
        solve_problem(problem, np.array([-1.2, 1.0]), np.array([100.0]), max_seconds=1e-9)
    assert info.value.status == "Maximum_WallTime_Exceeded"


def test_a_capped_solve_is_usable_but_not_converged():
    """Maximum_Iterations_Exceeded: a usable warm start (success) but not a solution (converged is False)."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    nlp = {"x": x, "p": p, "f": p * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2, "g": x[0] + x[1] - 10.0}
    problem = BuiltProblem("rosenbrock", nlp, Layout((("x", (2,)),)), Layout((("p", (1,)),)), 1)
    result = solve_problem(problem, np.array([-1.2, 1.0]), np.array([100.0]), max_iter=2)
    assert result.status == "Maximum_Iterations_Exceeded" and result.success and not result.converged


def test_a_capped_solve_on_a_flat_objective_within_the_constraint_tolerance_has_stalled():
    """The stall rule: iteration cap, objective flat over the window, feasible to 1e-4; anything else has not."""
    from cdsp.learn.constant_metric.ipopt import STALL_WINDOW, stalled

    flat = [-0.88151669, -0.88151665] * STALL_WINDOW
    assert stalled("Maximum_Iterations_Exceeded", flat, 3.3e-5)
    assert not stalled("Maximum_Iterations_Exceeded", flat, 5.7e-4)  # too infeasible
    assert not stalled("Maximum_Iterations_Exceeded", np.linspace(1.0, 0.9, STALL_WINDOW), 0.0)  # still moving
    assert not stalled("Maximum_Iterations_Exceeded", flat[: STALL_WINDOW - 1], 0.0)  # too few iterations
    assert not stalled("Restoration_Failed", flat, 0.0)


def test_solves_in_two_threads_at_once_each_report_their_own_outcome():
    """Each solve checks out its own solver: one solver's statistics would mix the two threads' solves."""
    import threading

    from cdsp.learn.constant_metric import ipopt

    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    nlp = {"x": x, "p": p, "f": p * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2, "g": x[0] + x[1] - 10.0}
    problem = BuiltProblem("rosenbrock", nlp, Layout((("x", (2,)),)), Layout((("p", (1,)),)), 1)
    starts = {"near": np.array([2.0, 8.0]), "far": np.array([-30.0, 40.0])}
    alone = {name: solve_problem(problem, start, np.array([100.0])) for name, start in starts.items()}
    assert alone["near"].iterations != alone["far"].iterations
    together = {}

    def solve(name):
        together[name] = [solve_problem(problem, starts[name], np.array([100.0])) for _ in range(20)]

    threads = [threading.Thread(target=solve, args=(name,)) for name in starts]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for name, results in together.items():
        for result in results:
            assert result.iterations == alone[name].iterations and result.status == alone[name].status
            np.testing.assert_array_equal(result.x, alone[name].x)
    key = next(k for k in ipopt._idle if k[0] is problem)
    assert 1 <= len(ipopt._idle[key]) <= 2  # a second solver only while the first was in use


def test_the_solver_pool_keeps_the_most_recent_problems(monkeypatch):
    from cdsp.learn.constant_metric import ipopt

    monkeypatch.setattr(ipopt, "POOLED_PROBLEMS", 2)
    problems = [_problem(lambda x, p, k=k: ca.sumsqr(x - k) * p) for k in range(3)]
    for problem in problems:
        assert solve_problem(problem, np.zeros(2), np.array([1.0])).success
    kept = [k[0] for k in ipopt._idle]
    assert problems[0] not in kept and problems[1] in kept and problems[2] in kept
