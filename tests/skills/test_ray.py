"""The same library and tune on a local Ray with 2 workers as on the built-in pool: identical JSON."""

import json
import math
import sys

import pytest
from test_library import short

from cdsp.bench.journal import without_timing
from cdsp.skills import candidate_grid, fit_library, tune_library

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'cdsp[ray]')")
pytestmark = pytest.mark.ray

SIX = ("Angle", "Sine", "CShape", "GShape", "WShape", "Snake")


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray with 2 CPUs for the module (started once: about 10 s)."""
    from cdsp.bench.runner import THREAD_VARIABLES

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=256 * 1024**2,
             runtime_env={"env_vars": dict.fromkeys(THREAD_VARIABLES, "1")})  # fmt: skip
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the test's task functions go by value
    yield
    ray.shutdown()


def comparable(index):
    """The index without wall-clock times and the model files' hashes (the files hold the fit's times)."""
    return {**without_timing(index), "skills": {name: {k: v for k, v in without_timing(entry).items() if k != "sha256"}
                                                for name, entry in index["skills"].items()}}  # fmt: skip


def same(a, b, tol=1e-12):
    """Equal JSON values, numbers to ``tol`` relative."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(same(x, y, tol) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or math.isclose(a, b, rel_tol=tol, abs_tol=0.0)
    return a == b


def test_a_library_of_six_lasa_skills_is_identical_on_ray_and_on_the_pool(tmp_path, local_ray):
    skills = [short(name) for name in SIX]
    options = {"n_components": 3}
    pool = fit_library(skills, tmp_path / "pool", options=options, jobs=2, progress=False)
    on_ray = fit_library(skills, tmp_path / "ray", options=options, executor="ray", jobs=2, progress=False)
    assert all(entry["status"] == "ok" for entry in pool["skills"].values())
    assert same(comparable(pool), comparable(on_ray))
    for name in SIX:  # the model files differ only in the fit's wall-clock times
        files = [json.loads((tmp_path / where / f"{name}.json").read_text()) for where in ("pool", "ray")]
        assert same(without_timing(files[0]), without_timing(files[1]))


def test_a_3x3_tune_is_identical_on_ray_and_on_the_pool(tmp_path, local_ray):
    grid = candidate_grid(["cdsp"], [2, 3, 4], [0.5, 1.0, 2.0])
    skill = short("Angle")
    pool = tune_library([skill], tmp_path / "pool", candidates=grid, jobs=2, progress=False)
    on_ray = tune_library([skill], tmp_path / "ray", candidates=grid, executor="ray", jobs=2, progress=False)
    assert len(pool["skills"]["Angle"]["tuning"]["candidates"]) == 9
    assert same(comparable(pool), comparable(on_ray))
