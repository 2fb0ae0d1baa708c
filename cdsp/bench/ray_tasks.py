"""Run independent tasks on Ray: a local instance started for the run, or an existing cluster.

The counterpart of the built-in pool of :mod:`cdsp.bench.runner`, with the same contract: a
task that raises gives its exception as its result; a task whose worker dies (killed, out of
memory) is run once more in a fresh worker, by Ray (``max_retries=1``), and if that worker dies
too its result is a :class:`~cdsp.exceptions.WorkerLostError`; finished results reach ``done``
in completion order, and a stop request (SIGINT / SIGTERM, raised in this process by the
runner's handler while it waits) cancels what is left.

Each task runs on one CPU with one BLAS / OpenMP thread (the thread variables are set in the
workers' runtime environment before they start, and threadpoolctl is applied in the task), so
a result is the same number the pool computes.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from cdsp._extras import require
from cdsp.exceptions import ParameterError, WorkerLostError
from cdsp.executor import Executor

#: Object store of a local Ray [bytes]: tasks send demonstrations and models (kB to a few MB),
#: and Ray's default (30 % of the memory) would take 7 GB of /dev/shm on the reference machine.
LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2

#: How long a wait for the next result lasts before the loop looks again [s]: short, so that a
#: stop request is acted on at once.
_WAIT_S = 0.2


def run_on_ray(
    function: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    executor: Executor,
    jobs: int,
    done: Callable[[int, Any], None],
    check_stop: Callable[[], None],
) -> None:
    """Run ``function(*task)`` for every task on Ray, handing each result to ``done(index, result)``.

    Args:
        function: A picklable function (module level).
        tasks: Argument tuples.
        executor: ``Executor("ray")`` (a local Ray with ``jobs`` CPUs, started and shut down
            here) or one with an address (an existing cluster, left running).
        jobs: CPUs of a local Ray.
        done: Called in this process for each finished task, in completion order.
        check_stop: Raises the pending stop request, if any (called between waits).
    """
    from cdsp.bench.runner import THREAD_VARIABLES

    ray = require("ray", "ray", "--executor ray (Ray)")
    env_vars = {name: "1" for name in THREAD_VARIABLES}
    with _ray_session(ray, executor, jobs, env_vars):
        remote = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=False)(_single_threaded_task)
        shared = _SharedArguments(ray)
        refs = {remote.remote(function, *shared.of(task)): index for index, task in enumerate(tasks)}
        pending = list(refs)
        try:
            while pending:
                check_stop()
                try:
                    ready, pending = ray.wait(pending, num_returns=1, timeout=_WAIT_S)
                except KeyboardInterrupt:  # Ray turns the stop raised in its wait into a plain KeyboardInterrupt
                    check_stop()
                    raise
                for ref in ready:
                    done(refs[ref], _result(ray, ref))
        finally:
            for ref in pending:  # stopped, or a handler failed: nothing more may run
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)


class _SharedArguments:
    """An argument object that several tasks share (a skill's demonstrations, sent with each of its folds) goes
    to the object store once; the tasks get a reference, which Ray resolves to the value in the worker."""

    _PLAIN = (bool, int, float, str, bytes, type(None))

    def __init__(self, ray: Any) -> None:
        self._ray = ray
        self._refs: dict[int, tuple[Any, Any]] = {}  # id -> (the object, kept alive; its reference)

    def of(self, task: tuple[Any, ...]) -> list[Any]:
        return [argument if isinstance(argument, self._PLAIN) else self._ref(argument) for argument in task]

    def _ref(self, argument: Any) -> Any:
        key = id(argument)
        if key not in self._refs:
            self._refs[key] = (argument, self._ray.put(argument))
        return self._refs[key][1]


def _result(ray: Any, ref: Any) -> Any:
    """The task's result, or the error that stands for it."""
    try:
        return ray.get(ref)
    except (ray.exceptions.WorkerCrashedError, ray.exceptions.OutOfMemoryError, ray.exceptions.NodeDiedError,
            ray.exceptions.LocalRayletDiedError) as exc:  # fmt: skip
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return WorkerLostError(f"the worker died twice while running this task (Ray: {first_line})")
    except ray.exceptions.RayTaskError as exc:  # the task could not run (e.g. its arguments did not unpickle)
        return exc.as_instanceof_cause()


@contextlib.contextmanager
def _ray_session(ray: Any, executor: Executor, jobs: int, env_vars: dict[str, str]) -> Iterator[None]:
    """``ray.init`` for the run, unless Ray is already initialised in this process (then it is used as it is)."""
    from cdsp.bench.runner import STOP_SIGNALS

    if ray.is_initialized():
        yield
        return
    if jobs < 1:
        raise ParameterError(f"expected jobs >= 1, got {jobs}")
    options: dict[str, Any] = dict(runtime_env={"env_vars": env_vars}, include_dashboard=False,
                                   log_to_driver=False, logging_level="warning", configure_logging=True)  # fmt: skip
    if executor.is_local:
        options.update(num_cpus=jobs, object_store_memory=LOCAL_OBJECT_STORE_BYTES)
    else:
        options.update(address=executor.address)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # a library run sends no usage statistics anywhere
    handlers = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    try:
        ray.init(**options)
    except Exception as exc:  # noqa: BLE001 -- ConnectionError, RuntimeError, ...: reported as one line
        where = "start a local Ray" if executor.is_local else f"connect to the Ray cluster at {executor.address}"
        raise ParameterError(f"could not {where}: {type(exc).__name__}: {exc} (--executor pool runs without Ray)") from exc
    finally:
        for signum, handler in handlers.items():  # ray.init installs its own SIGINT handler: the run's stop comes first
            if handler is not None:
                signal.signal(signum, handler)
    try:
        yield
    finally:
        ray.shutdown()


def _single_threaded_task(function: Callable[..., Any], *task: Any) -> Any:
    """``function(*task)`` in a Ray worker, on one BLAS thread; an exception is the result."""
    from threadpoolctl import threadpool_limits

    from cdsp.bench.runner import _guarded

    with threadpool_limits(1):
        return _guarded(function, task)
