"""The benchmark task runner: order, errors handed back, worker processes, stopping on a signal."""

import functools
import multiprocessing
import os
import signal
import threading
import time

import pytest
import worker_deaths

from cdsp.bench.runner import BenchmarkInterrupted, run_tasks


def square_or_fail(x):
    if x < 0:
        raise ValueError(f"negative {x}")
    return x * x


def blas_threads(_):
    return os.environ.get("OPENBLAS_NUM_THREADS")


@pytest.mark.parametrize("jobs", [1, 2])
def test_results_keep_task_order_and_errors_are_returned(jobs):
    results = run_tasks(square_or_fail, [(3,), (-1,), (2,)], jobs=jobs, progress=False)
    assert results[0] == 9 and results[2] == 4
    assert isinstance(results[1], ValueError) and "negative -1" in str(results[1])


def test_workers_are_single_threaded():
    assert run_tasks(blas_threads, [(0,), (1,)], jobs=2, progress=False) == ["1", "1"]


def test_jobs_must_be_positive():
    with pytest.raises(ValueError, match="jobs"):
        run_tasks(square_or_fail, [(1,)], jobs=0)


# --------------------------------------------------------------------- stopping on a signal


def sleep_for(seconds):
    time.sleep(seconds)
    return seconds


@functools.lru_cache(maxsize=1)
def _solver():
    import casadi as ca

    x = ca.MX.sym("x", 300)
    return ca.nlpsol("s", "ipopt", {"x": x, "f": ca.sum1((x - ca.sin(ca.cumsum(x))) ** 4)},
                     {"print_time": False, "ipopt.print_level": 0, "ipopt.max_iter": 200})  # fmt: skip


def solve_for(seconds):
    """IPOPT solves in a loop: CasADi turns an interrupt during a solve into a stopped solve and goes on."""
    solver = _solver()  # built by the first task (building does not look at signals)
    started = time.perf_counter()
    while time.perf_counter() - started < seconds:
        solver(x0=0)
    return seconds


@pytest.mark.parametrize(("jobs", "signum", "function"), [
    (1, signal.SIGINT, sleep_for), (2, signal.SIGINT, sleep_for), (2, signal.SIGTERM, sleep_for),
    (1, signal.SIGINT, solve_for),
])  # fmt: skip
def test_a_signal_stops_the_run_at_once_and_keeps_the_finished_tasks(jobs, signum, function):
    """The running tasks are cut (they would take 60 s), the finished one was handed over."""
    handed, sent = [], []

    def on_result(index, result):
        handed.append(index)
        sent.append(time.perf_counter())
        threading.Timer(0.5, os.kill, (os.getpid(), signum)).start()  # while the long tasks run

    previous = signal.getsignal(signum)
    with pytest.raises(BenchmarkInterrupted) as caught:
        run_tasks(function, [(0.0,), (60.0,), (60.0,)], jobs=jobs, progress=False, on_result=on_result)
    stopped_after = time.perf_counter() - sent[0] - 0.5
    assert handed == [0]
    assert caught.value.signum == signum and caught.value.exit_code == 128 + signum
    assert stopped_after < 15.0, f"stopped {stopped_after:.1f} s after the signal"  # about 1 s; a loose bound
    assert multiprocessing.active_children() == []  # the workers are gone
    assert signal.getsignal(signum) is previous


def test_a_signal_while_a_result_is_handed_over_waits_for_it():
    """The task being written is kept whole; the run stops right after."""
    saved = []

    def on_result(index, result):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)  # the signal arrives in here
        saved.append(index)

    with pytest.raises(BenchmarkInterrupted):
        run_tasks(sleep_for, [(0.0,), (0.0,)], jobs=1, progress=False, on_result=on_result)
    assert saved == [0]


def test_a_task_whose_worker_dies_is_run_again_and_then_reported_without_losing_the_others(tmp_path):
    """A worker killed (out of memory, say) costs one retry, then the task's result is the error; the rest finish."""
    from cdsp.exceptions import WorkerLostError

    kept = {}
    flag = str(tmp_path / "flag")
    results = run_tasks(worker_deaths.dispatch, worker_deaths.tasks(flag), jobs=2, progress=False,
                        on_result=kept.__setitem__)  # fmt: skip
    assert isinstance(results[0], WorkerLostError) and "died 2 times" in str(results[0])
    assert results[1:] == [16, flag, 25]
    assert sorted(kept) == [0, 1, 2, 3]

