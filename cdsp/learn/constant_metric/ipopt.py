"""Solving a built problem with IPOPT (exact derivatives: CasADi's AD, or the problem's own), errors owned by cdsp."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import threading
import time
from typing import Any

import casadi as ca
import numpy as np

from cdsp.exceptions import SolverError
from cdsp.learn.constant_metric.problem import BuiltProblem

#: IPOPT statuses after which the point it returns is a local solution: a fit's final solve
#: must end with one of these (:attr:`SolveResult.converged`).
CONVERGED_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})

#: IPOPT statuses after which the point it returns is usable as a warm start, though not a
#: solution (an intermediate solve capped in iterations on purpose).
_USABLE_STATUSES = CONVERGED_STATUSES | {
    "Maximum_Iterations_Exceeded",
    "Search_Direction_Becomes_Too_Small",
    "Feasible_Point_Found",
}

#: IPOPT's status when the wall-clock safety stop ends a solve.
WALL_TIME_STATUS = "Maximum_WallTime_Exceeded"

#: Wall-clock safety stop of one solve [s]. Solves are limited by iterations, so results do not
#: depend on the machine's speed or load; this only ends a solve that would run for far longer
#: than any fit needs, and the solve is then an error (never a silently different result).
SAFETY_SECONDS = 600.0

#: A solve that reaches its iteration cap has converged all the same when, over its last
#: STALL_WINDOW iterations, the objective moved by at most STALL_RELATIVE_CHANGE (relative) and
#: its final point violates the constraints by at most STALL_CONSTRAINT_VIOLATION (IPOPT's own
#: default ``constr_viol_tol``). The LMIs are equalities on Cholesky-factored slacks, which are
#: rank deficient where an LMI is active: IPOPT can then circle a stationary point a little
#: infeasible (3e-5) for thousands of iterations without meeting its 1e-8 tolerance. The
#: certificate is checked on (A, M) independently afterwards, so this loses no guarantee.
STALL_WINDOW = 50
STALL_RELATIVE_CHANGE = 1e-7
STALL_CONSTRAINT_VIOLATION = 1e-4


@dataclasses.dataclass(frozen=True, eq=False)
class SolveResult:
    """What IPOPT returned.

    Attributes:
        x: shape (n,), the final point.
        objective: objective value there.
        constraint_violation: largest violation of the constraints' bounds there.
        status: IPOPT's return status.
        iterations: IPOPT iterations.
        seconds: wall time of the solve.
        success: whether the status is one after which ``x`` is a usable point (a solution,
            or the last iterate of a solve that reached its iteration cap).
        stalled: the solve reached its iteration cap at a stationary point (:func:`stalled`).
    """

    x: np.ndarray
    objective: float
    constraint_violation: float
    status: str
    iterations: int
    seconds: float
    success: bool
    stalled: bool = False

    @property
    def converged(self) -> bool:
        """Whether IPOPT solved the problem (to its tolerance or its acceptable level), or stalled at a stationary point."""
        return self.status in CONVERGED_STATUSES or self.stalled


def stalled(status: str, objectives: Any, constraint_violation: float) -> bool:
    """Whether a solve stopped by its iteration cap sits at a stationary point (see :data:`STALL_WINDOW`).

    Args:
        status: IPOPT's return status.
        objectives: the objective at each iteration (CasADi's ``stats()["iterations"]["obj"]``).
        constraint_violation: the final point's largest constraint violation.
    """
    recent = np.asarray(list(objectives)[-STALL_WINDOW:], dtype=np.float64)
    if status != "Maximum_Iterations_Exceeded" or len(recent) < STALL_WINDOW or not np.all(np.isfinite(recent)):
        return False
    change = float(recent.max() - recent.min()) / (1.0 + float(np.abs(recent).max()))
    return change <= STALL_RELATIVE_CHANGE and constraint_violation <= STALL_CONSTRAINT_VIOLATION


#: Solvers are kept for this many problems and options (creating one builds the exact Hessian).
POOLED_PROBLEMS = 32

_idle: collections.OrderedDict[tuple, list[ca.Function]] = collections.OrderedDict()
_pool_lock = threading.Lock()


@contextlib.contextmanager
def _checked_out(problem: BuiltProblem, max_iter: int, tol: float, max_seconds: float):
    """An IPOPT solver of ``problem`` that no other thread uses until it is given back.

    A CasADi solver reports the statistics (status, iterations) of one memory slot only, so two
    threads solving with one solver at once could read each other's: each solve checks out its
    own. Solvers are kept and reused (the most recently used ``POOLED_PROBLEMS`` problems), so a
    thread builds a new one only when every built one is in use.
    """
    key = (problem, max_iter, tol, max_seconds)
    with _pool_lock:
        idle = _idle.get(key)
        solver = idle.pop() if idle else None
    if solver is None:  # built outside the lock: another thread's solve need not wait for it
        solver = _new_solver(problem, max_iter, tol, max_seconds)
    try:
        yield solver
    finally:
        with _pool_lock:
            _idle.setdefault(key, []).append(solver)
            _idle.move_to_end(key)
            while len(_idle) > POOLED_PROBLEMS:
                _idle.popitem(last=False)


def _new_solver(problem: BuiltProblem, max_iter: int, tol: float, max_seconds: float) -> ca.Function:
    options = {
        **problem.solver_options,  # first: the settings below are not the problem's to change
        "print_time": False,
        # a NaN at a trial point makes IPOPT shorten its step (and a NaN result is an error here):
        # CasADi's own stderr warning about it would only alarm the user
        "show_eval_warnings": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max_iter,
        "ipopt.tol": tol,
        "ipopt.acceptable_tol": max(tol * 100, 1e-6),
        "ipopt.acceptable_iter": 10,
        "ipopt.max_wall_time": max_seconds,
        "ipopt.hessian_approximation": "exact",
    }
    return ca.nlpsol("cdsp_" + problem.name.split()[0], "ipopt", problem.nlp, options)


def solve_problem(
    problem: BuiltProblem,
    x0: np.ndarray,
    parameters: np.ndarray,
    *,
    lbx: np.ndarray | None = None,
    ubx: np.ndarray | None = None,
    max_iter: int = 300,
    tol: float = 1e-8,
    max_seconds: float = SAFETY_SECONDS,
) -> SolveResult:
    """Run IPOPT on ``problem`` from ``x0`` (constraints ``g = 0``, or within the problem's ``lbg``/``ubg``).

    The solve is limited by ``max_iter``; ``max_seconds`` is a safety stop only.

    Raises:
        SolverError: IPOPT stopped on an error (NaN in the evaluation, restoration failure,
            ...), keeping its status and iteration count; or the solve hit the ``max_seconds``
            safety stop (status :data:`WALL_TIME_STATUS`).
    """
    n = problem.variables.size
    lbx = np.full(n, -np.inf) if lbx is None else lbx
    ubx = np.full(n, np.inf) if ubx is None else ubx
    lbg = 0.0 if problem.lbg is None else problem.lbg
    ubg = 0.0 if problem.ubg is None else problem.ubg
    with _checked_out(problem, int(max_iter), float(tol), float(max_seconds)) as solver:
        start = time.perf_counter()
        try:
            solution = solver(x0=x0, p=parameters, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        except RuntimeError as exc:  # CasADi raises RuntimeError for evaluation failures
            raise SolverError(f"IPOPT failed on the {problem.name} problem: {exc}", status="Exception",
                              iterations=0) from None  # fmt: skip
        seconds = time.perf_counter() - start
        stats = solver.stats()
    status = str(stats.get("return_status", "Unknown"))
    iterations = int(stats.get("iter_count", 0))
    x = np.asarray(solution["x"], dtype=np.float64).ravel()
    g = np.asarray(solution["g"], dtype=np.float64).ravel()
    objective = float(solution["f"])
    if problem.lbg is None:
        violation = float(np.abs(g).max()) if g.size else 0.0
    else:
        violation = float(max(np.max(problem.lbg - g, initial=0.0), np.max(g - problem.ubg, initial=0.0)))
    finite = bool(np.all(np.isfinite(x)) and np.isfinite(objective))
    if status == WALL_TIME_STATUS:
        raise SolverError(
            f"IPOPT stopped the {problem.name} problem at its safety time limit of {max_seconds:g} s after "
            f"{iterations} iterations: the machine is far slower or busier than this fit needs; the fit is "
            "refused rather than returning a different, time-limited result",
            status=status,
            iterations=iterations,
        )
    success = status in _USABLE_STATUSES and finite
    if not finite:
        raise SolverError(
            f"IPOPT returned non-finite values on the {problem.name} problem (status {status})",
            status=status,
            iterations=iterations,
        )
    objectives = stats.get("iterations", {}).get("obj", [])
    return SolveResult(x, objective, violation, status, iterations, seconds, success, stalled(status, objectives, violation))
