"""Tasks on a local Ray: the runner's contract (results in order, errors as results, worker deaths retried once),
and a benchmark suite on Ray equal to the same suite on the pool."""

import os
import sys

import pytest
import worker_deaths

from cdsp.bench.journal import without_timing
from cdsp.bench.runner import run_tasks
from cdsp.exceptions import WorkerLostError

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'cdsp[ray]')")
pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def local_ray():
    from cdsp.bench.ray_tasks import LOCAL_OBJECT_STORE_BYTES
    from cdsp.bench.runner import THREAD_VARIABLES

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=LOCAL_OBJECT_STORE_BYTES,
             runtime_env={"env_vars": dict.fromkeys(THREAD_VARIABLES, "1")})  # fmt: skip
    for module in (sys.modules[__name__], worker_deaths):  # the tests' task functions go by value
        ray.cloudpickle.register_pickle_by_value(module)
    yield
    ray.shutdown()


def square_or_fail(value):
    if value < 0:
        raise ValueError(f"negative: {value}")
    return value * value


def blas_threads(_):
    return os.environ.get("OPENBLAS_NUM_THREADS")


def test_a_task_that_kills_its_worker_is_retried_once_then_reported(tmp_path, local_ray):
    flag = str(tmp_path / "flag")
    kept = {}
    results = run_tasks(worker_deaths.dispatch, worker_deaths.tasks(flag), jobs=2, executor="ray", progress=False,
                        on_result=kept.__setitem__)  # fmt: skip
    assert isinstance(results[0], WorkerLostError) and "died twice" in str(results[0])
    assert results[1:] == [16, flag, 25]
    assert sorted(kept) == [0, 1, 2, 3]


def test_results_come_back_in_task_order_with_errors_as_results_on_one_blas_thread(local_ray):
    shared = list(range(1000))  # one object shared by every task goes to the object store once
    results = run_tasks(square_or_fail, [(3,), (-1,), (2,)], jobs=2, executor="ray", progress=False)
    assert results[0] == 9 and results[2] == 4 and isinstance(results[1], ValueError)
    assert run_tasks(blas_threads, [(shared,), (shared,)], executor="ray", progress=False) == ["1", "1"]


def test_a_benchmark_on_ray_gives_the_pool_s_results(tmp_path, local_ray):
    from cdsp.bench.lasa import run_lasa_benchmark

    options = dict(shapes=["Line", "Sine"], methods=["cdsp", "gmr"], fit_options={"n_components": 2}, figures=False,
                   progress=False, jobs=2)  # fmt: skip
    pool = run_lasa_benchmark(out_dir=tmp_path / "pool", **options)
    on_ray = run_lasa_benchmark(out_dir=tmp_path / "ray", executor="ray", **options)
    assert pool["complete"] and without_timing(pool["results"]) == without_timing(on_ray["results"])
