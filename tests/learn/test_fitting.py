"""Tests of cdsp.learn.fitting: the dispatcher, its argument checks, goals, determinism, progress."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp import DemonstrationError, ParameterError, methods
from cdsp.learn import fitting as fit_module
from tests.conftest import spiral_demonstrations

FAST = dict(n_components=3, refine_samples=100, refine_iterations=15)


def test_every_registered_method_has_a_fitter():
    """The registry of cdsp.methods and the dispatcher's fitters name the same methods."""
    assert set(fit_module.FITTERS) == set(methods.NAMES)
    assert all(callable(fitter) for fitter in fit_module.FITTERS.values())


@pytest.mark.parametrize("name", methods.NAMES)
def test_each_method_is_fitted_by_its_fitter(spiral2d, monkeypatch, name):
    """fit(method=name) hands the checked options and the scaled data to FITTERS[name], and returns its result."""
    seen = []

    def fitter(data, options, record):
        seen.append((data, options, record))
        return "model"

    monkeypatch.setitem(fit_module.FITTERS, name, fitter)
    assert cdsp.fit(spiral2d, method=name, n_components=(3, 4), seed=2) == "model"
    ((data, options, record),) = seen
    assert options.method == name and options.em.n_components == (3, 4) and options.em.seed == 2
    assert (options.state_dependent is not None) == (name == "cdsp-sd") == (options.region is not None)
    assert np.allclose(data.goal, spiral2d[0].goal) and len(data.z) == sum(d.n_samples for d in spiral2d)
    assert record.info["method"] == name and record.info["hyper_parameters"]["n_components"] == [3, 4]


def test_fit_is_deterministic_for_a_seed(spiral2d):
    """Two fits with the same seed give the same model."""
    p1 = cdsp.fit(spiral2d, seed=3, **FAST)
    p2 = cdsp.fit(spiral2d, seed=3, **FAST)
    np.testing.assert_array_equal(p1.a, p2.a)
    np.testing.assert_array_equal(p1.metric, p2.metric)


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
    with pytest.raises(ParameterError):
        cdsp.fit(spiral2d, **kwargs)


def test_progress_lines_go_to_the_callback(spiral2d, capsys):
    """progress= gets one line per stage (nothing printed); without it and verbose the fit is silent."""
    lines: list[str] = []
    cdsp.fit(spiral2d, progress=lines.append, **FAST)
    assert any("K=3 (1/1)" in line for line in lines) and any("selected" in line for line in lines)
    cdsp.fit(spiral2d, **FAST)
    assert capsys.readouterr().err == ""


# --------------------------------------------------------------------- determinism


def _saved_without_timings(model, path) -> str:
    """The saved model file's JSON without its timing fields (:data:`cdsp.bench.journal.TIMING_KEYS`, at any depth)."""
    import json

    from cdsp.bench.journal import without_timing

    cdsp.save(model, path)
    return json.dumps(without_timing(json.loads(path.read_text())), sort_keys=True)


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


def test_fits_in_several_threads_at_once_give_the_models_fitted_one_at_a_time():
    """Every IPOPT solve checks out a solver of its own: fits may run in threads (one shared solver crashed)."""
    import threading

    from threadpoolctl import threadpool_limits

    datasets = [spiral_demonstrations(2, n_samples=120, seed=seed) for seed in range(4)]
    alone = [cdsp.fit(demos, method="cdsp", n_components=2) for demos in datasets]
    together = [None] * len(datasets)

    def fit(i):
        together[i] = cdsp.fit(datasets[i], method="cdsp", n_components=2)

    threads = [threading.Thread(target=fit, args=(i,)) for i in range(len(datasets))]
    # BLAS's thread count is one per process: the first fit to end would restore it under the others
    with threadpool_limits(limits=1):
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    for one, other in zip(alone, together, strict=True):
        np.testing.assert_array_equal(one.a, other.a)
        np.testing.assert_array_equal(one.metric, other.metric)
        assert one.info["iterations"] == other.info["iterations"]
