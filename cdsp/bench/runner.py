"""Run benchmark tasks in single-threaded worker processes, with a progress bar, and stop them on a signal.

Each worker is a spawned process pinned to one BLAS / OpenMP thread, so two workers on the
two cores of the reference machine do not fight over threads (OpenBLAS threads made small
solves 100x slower on a busy machine); with ``jobs=1`` the tasks run in the calling process,
also on one BLAS thread, so a result never depends on the thread count. A task that raises is
returned as its exception, so one broken task does not lose a long run. A task whose worker
dies (killed, out of memory, a crash in C code) is run once more in a fresh worker; if that one
dies too, the task's result is a :class:`~cdsp.exceptions.WorkerLostError` and the other tasks
carry on. The pool is pebble's (``concurrent.futures``' pool cannot tell which task killed a
worker: one death breaks the whole pool). ``executor`` runs the same tasks on Ray instead
(:mod:`cdsp.bench.ray_tasks`, :mod:`cdsp.executor`).

SIGINT and SIGTERM (:func:`stop_on_signals`) stop a run at once: the workers are terminated
(a solve in C code does not wait to finish) and :class:`BenchmarkInterrupted` is raised in
the calling process, after the handler of the last finished task (``on_result``) has
completed: a task is either handed over whole or not at all. Workers ignore SIGINT, so a
Ctrl-C in the terminal reaches them only through the calling process.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from cdsp.exceptions import ParameterError, WorkerLostError
from cdsp.executor import Executor, parse_executor

THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)

#: The signals that stop a benchmark run.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: While a task runs in the calling process, a stop request is repeated this often [s]
#: (by SIGALRM): CasADi turns an interrupt during a solve into a stopped solve and carries on.
_REPEAT_S = 0.1


class BenchmarkInterrupted(KeyboardInterrupt):
    """A benchmark run stopped by SIGINT or SIGTERM.

    A :class:`KeyboardInterrupt`, so that no ``except Exception`` of a task swallows it.

    Attributes:
        signum: The signal's number.
        exit_code: ``128 + signum`` (130 for SIGINT, 143 for SIGTERM), the shell's convention.
        done, total: Tasks finished (with the reused ones) and tasks of the run, once known.
        folder: Where the finished tasks are kept (None for a run that writes nothing).
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        self.done: int | None = None
        self.total: int | None = None
        self.folder: Any = None
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}")


class _Stop:
    """The state of :func:`stop_on_signals`: the signal received, and where it may be raised."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.acknowledged = False  # the interruption is being handled: raise nothing more
        self.deferring = 0  # inside a section that must not be cut (handing over a finished task)
        self.in_process = False  # a task runs in this process (the request is repeated)
        self._previous_alarm: Any = None

    def handle(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
        if self.acknowledged or self.deferring:
            return
        if self.in_process and self._previous_alarm is None:
            self._previous_alarm = signal.signal(signal.SIGALRM, self._repeat)
            signal.setitimer(signal.ITIMER_REAL, _REPEAT_S, _REPEAT_S)
        raise BenchmarkInterrupted(self.signum)

    def _repeat(self, signum: int, frame: Any) -> None:
        if self.in_process and not self.acknowledged and not self.deferring and self.signum is not None:
            raise BenchmarkInterrupted(self.signum)

    def stop_repeating(self) -> None:
        if self._previous_alarm is not None:
            signal.setitimer(signal.ITIMER_REAL, 0.0, 0.0)
            signal.signal(signal.SIGALRM, self._previous_alarm)
            self._previous_alarm = None

    def check(self) -> None:
        """Raise the pending interruption, if any (outside a deferred section)."""
        if self.signum is not None and not self.acknowledged and not self.deferring:
            raise BenchmarkInterrupted(self.signum)

    def acknowledge(self) -> None:
        """The interruption is being handled: later signals raise nothing."""
        self.acknowledged = True
        self.stop_repeating()

    @contextlib.contextmanager
    def running_here(self) -> Iterator[None]:
        """A task runs in this process: a stop request is repeated until it leaves the task."""
        self.in_process = True
        try:
            yield
        finally:
            self.in_process = False
            self.stop_repeating()

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """A section a signal must not cut: the interruption is raised when it ends."""
        self.deferring += 1
        try:
            yield
        finally:
            self.deferring -= 1
        self.check()


_active: _Stop | None = None


@contextlib.contextmanager
def stop_on_signals() -> Iterator[_Stop | None]:
    """Turn SIGINT and SIGTERM into :class:`BenchmarkInterrupted` for the duration.

    Re-entrant (an inner use joins the outer one). Outside the main thread signals cannot be
    handled and this does nothing (yields None).
    """
    global _active
    if _active is not None:
        yield _active
        return
    if threading.current_thread() is not threading.main_thread():
        yield None
        return
    stop = _Stop()
    previous = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    for signum in STOP_SIGNALS:
        signal.signal(signum, stop.handle)
    _active = stop
    try:
        yield stop
    finally:
        stop.acknowledge()  # no repeat may arrive once the old handlers are back
        _active = None
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def run_tasks(
    function: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 2,
    progress: bool = True,
    desc: str = "bench",
    describe: Callable[[Any], str] | None = None,
    on_result: Callable[[int, Any], None] | None = None,
    reused: int = 0,
    executor: str | Executor | None = None,
) -> list[Any]:
    """``[function(*task) for task in tasks]``, in ``jobs`` worker processes.

    Args:
        function: a module-level function (it is pickled to the workers).
        tasks: argument tuples.
        jobs: worker processes; 1 runs in this process (single-threaded BLAS too).
        progress: show a tqdm bar on stderr and, with ``describe``, a line per result.
        desc: the bar's label.
        describe: result -> one line printed when the task finishes.
        on_result: ``(index, result)`` -> None, called in this process as each task finishes
            (in completion order), before the next signal can stop the run.
        reused: tasks of the run finished earlier (the bar starts there).
        executor: ``"pool"`` (default), ``"ray"``, a Ray address, or an
            :class:`~cdsp.executor.Executor`; with ``"pool"`` and ``jobs=1`` the tasks
            run in this process.

    Returns:
        Results in the order of ``tasks``; a task that raised gives its exception object, a
        task whose worker died twice a :class:`~cdsp.exceptions.WorkerLostError`.

    Raises:
        BenchmarkInterrupted: SIGINT or SIGTERM arrived; the workers are terminated, the
            results handed to ``on_result`` so far are the finished tasks.
        ParameterError: ``jobs < 1``, an unknown executor, or Ray cannot start / connect.
        MissingExtraError: ``executor`` is Ray and the ``ray`` extra is not installed.
    """
    from tqdm import tqdm

    if jobs < 1:
        raise ParameterError(f"expected jobs >= 1, got {jobs}")
    executor = parse_executor(executor)
    executor.check_installed()
    results: list[Any] = [None] * len(tasks)
    bar = tqdm(total=len(tasks) + reused, initial=reused, desc=desc, unit="task", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)  # fmt: skip

    with stop_on_signals() as stop, bar:
        deferred = stop.deferred if stop is not None else contextlib.nullcontext

        def done(index: int, result: Any) -> None:
            with deferred():
                results[index] = result
                if on_result is not None:
                    on_result(index, result)
            if progress and describe is not None and not isinstance(result, BaseException):
                bar.write(describe(result), file=sys.stderr)
            bar.update(1)

        if executor.kind == "ray":
            from cdsp.bench.ray_tasks import run_on_ray

            if tasks:
                run_on_ray(function, tasks, executor, jobs, done, stop.check if stop is not None else lambda: None)
        elif jobs == 1:
            with single_blas_thread():
                for index, task in enumerate(tasks):
                    with stop.running_here() if stop is not None else contextlib.nullcontext():
                        result = _guarded(function, task)
                    if stop is not None:
                        stop.check()  # interrupted while it ran: its result may be cut short
                    done(index, result)
        elif tasks:
            _run_in_workers(function, tasks, jobs, done, stop)
    return results


#: How often a task is started in a fresh worker when its worker dies.
ATTEMPTS = 2


def _run_in_workers(function: Callable[..., Any], tasks: Sequence[tuple[Any, ...]], jobs: int,
                    done: Callable[[int, Any], None], stop: _Stop | None) -> None:
    from pebble import ProcessExpired, ProcessPool

    with single_threaded_children():  # workers spawned now read the thread variables (replacements: init_worker)
        pool = ProcessPool(max_workers=jobs, initializer=init_worker, context=multiprocessing.get_context("spawn"))
    attempts = dict.fromkeys(range(len(tasks)), 0)

    def submit(index: int) -> concurrent.futures.Future:
        attempts[index] += 1
        return pool.schedule(_guarded, args=(function, tasks[index]))

    try:
        running = {submit(index): index for index in range(len(tasks))}
        while running:
            finished, _ = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in finished:
                index = running.pop(future)
                try:
                    result = future.result()
                except concurrent.futures.BrokenExecutor as exc:  # pebble: the workers die as they start
                    raise WorkerLostError(f"the worker processes die as they start ({exc}): is the calling script's "
                                          "work under 'if __name__ == \"__main__\":'? (workers are spawned)") from exc
                except ProcessExpired as exc:  # the worker died with this task: once more in a fresh one
                    if attempts[index] < ATTEMPTS:
                        running[submit(index)] = index
                        continue
                    result = WorkerLostError(f"the worker died {attempts[index]} times while running this task "
                                             f"(last exit code {exc.exitcode}: killed, out of memory?)")  # fmt: skip
                done(index, result)
    except BaseException as exc:
        pool.stop()  # terminates the workers, whatever they are computing
        if stop is not None and stop.signum is not None and not isinstance(exc, BenchmarkInterrupted):
            # a signal to the whole process group also ended the workers: report the signal
            raise BenchmarkInterrupted(stop.signum) from exc
        raise
    finally:
        pool.close()
        with contextlib.suppress(TimeoutError):
            pool.join(timeout=10.0)


def _guarded(function: Callable[..., Any], task: tuple[Any, ...]) -> Any:
    try:
        return function(*task)
    except Exception as exc:  # noqa: BLE001 -- handed back and reported by the caller
        return exc


def init_worker() -> None:
    """Pin a worker process to one BLAS / OpenMP thread; leave SIGINT to the calling process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Set the thread variables to 1 for the duration: workers spawned and libraries loaded meanwhile read them."""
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
    """One BLAS thread in this process for the duration.

    threadpoolctl limits the thread pools already loaded; the thread variables are set too,
    for the libraries loaded meanwhile (CasADi loads its own OpenBLAS with IPOPT, which
    threadpoolctl does not know, and which keeps the count it read when loaded).
    """
    from threadpoolctl import threadpool_limits

    with single_threaded_children(), threadpool_limits(1):
        yield
