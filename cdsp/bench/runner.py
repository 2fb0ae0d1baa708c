"""Run benchmark tasks in single-threaded worker processes, with a progress bar.

Each worker is a spawned process pinned to one BLAS / OpenMP thread, so two workers on the
two cores of the reference machine do not fight over threads (OpenBLAS threads made small
solves 100x slower on a busy machine). A task that raises is returned as its exception,
so one broken task does not lose a long run.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)


def run_tasks(
    function: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 2,
    progress: bool = True,
    desc: str = "bench",
    describe: Callable[[Any], str] | None = None,
) -> list[Any]:
    """``[function(*task) for task in tasks]``, in ``jobs`` worker processes.

    Args:
        function: a module-level function (it is pickled to the workers).
        tasks: argument tuples.
        jobs: worker processes; 1 runs in this process (single-threaded BLAS too).
        progress: show a tqdm bar on stderr and, with ``describe``, a line per result.
        desc: the bar's label.
        describe: result -> one line printed when the task finishes.

    Returns:
        Results in the order of ``tasks``; a task that raised gives its exception object.
    """
    from tqdm import tqdm

    if jobs < 1:
        raise ValueError(f"expected jobs >= 1, got {jobs}")
    results: list[Any] = [None] * len(tasks)
    bar = tqdm(total=len(tasks), desc=desc, unit="task", file=sys.stderr, disable=not progress, dynamic_ncols=True)

    def done(index: int, result: Any) -> None:
        results[index] = result
        if progress and describe is not None and not isinstance(result, BaseException):
            bar.write(describe(result), file=sys.stderr)
        bar.update(1)

    with bar:
        if jobs == 1:
            with single_blas_thread():
                for index, task in enumerate(tasks):
                    done(index, _guarded(function, task))
        else:
            with single_threaded_children(), concurrent.futures.ProcessPoolExecutor(
                max_workers=jobs, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker
            ) as pool:
                futures = {pool.submit(_guarded, function, task): index for index, task in enumerate(tasks)}
                try:
                    for future in concurrent.futures.as_completed(futures):
                        done(futures[future], future.result())
                except BaseException:
                    for future in futures:
                        future.cancel()
                    raise
    return results


def _guarded(function: Callable[..., Any], task: tuple[Any, ...]) -> Any:
    try:
        return function(*task)
    except Exception as exc:  # noqa: BLE001 -- handed back and reported by the caller
        return exc


def init_worker() -> None:
    """Pin a worker process to one BLAS / OpenMP thread."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Set the thread variables while workers are spawned (they read them on loading numpy)."""
    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update({name: "1" for name in THREAD_VARIABLES})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@contextlib.contextmanager
def single_blas_thread() -> Iterator[None]:
    """One BLAS thread in this process for the duration."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield
