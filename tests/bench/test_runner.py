"""The benchmark task runner: order, errors handed back, worker processes."""

import os

import pytest

from cdsp.bench.runner import run_tasks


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
