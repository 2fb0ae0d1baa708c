"""Tests of cdsp.learn.warp.fit (method cdsp-warp) and its options."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp.exceptions import ParameterError
from cdsp.learn.options import WarpOptions
from cdsp.primitives.warped import WarpedPrimitive
from tests.conftest import spiral_demonstrations

FAST = dict(n_components=2, refine_samples=100, refine_iterations=10)


def bent_demonstrations():
    """Demonstrations that curl on the way: a constant-metric field alone reproduces them poorly."""
    t = np.linspace(0.0, 2.0, 150)
    demos = []
    for i, scale in enumerate((1.0, 0.9, 1.1)):
        s = t / t[-1]
        x = np.column_stack([100 * scale * (1 - s) * np.cos(3 * s), 100 * scale * (1 - s) * np.sin(3 * s)])
        demos.append(cdsp.Demonstration.from_positions(t, x, goal=np.zeros(2), label=f"curl[{i}]"))
    return demos


@pytest.fixture(scope="module")
def multi_models_3():
    from cdsp.datasets.lasa import load_lasa

    return load_lasa("Multi_Models_3")


def test_the_warp_lowers_the_training_error_of_a_lasa_motion(multi_models_3):
    demos = multi_models_3
    model = cdsp.fit(demos, method="cdsp-warp")
    assert isinstance(model, WarpedPrimitive) and model.certified and model.method == "cdsp-warp"
    info = model.info
    assert info["selected"] == "warped" and info["warp_steps"] > 0 and info["warp_margin"] >= 0.1 - 1e-12
    assert info["warped_reproduction_sea_scaled"] < info["plain_reproduction_sea_scaled"]
    assert info["hyper_parameters"]["warp"]["target"] == "reproduction"
    for demo in demos:
        assert model.rollout(demo.x[0], demo.mean_dt, 5 * demo.n_samples).final_distance < 0.1  # [mm]


def test_the_plain_field_is_kept_when_the_warp_does_not_help():
    model = cdsp.fit(spiral_demonstrations(2, n_samples=120), method="cdsp-warp", **FAST)
    info = model.info
    assert info["selected"] == "plain" and model.warp.n_steps == 0
    assert info["plain_reproduction_sea_scaled"] <= info["warped_reproduction_sea_scaled"]
    assert info["reproduction_sea_scaled"] == info["plain_reproduction_sea_scaled"]


def test_lines_as_targets():
    model = cdsp.fit(bent_demonstrations(), method="cdsp-warp", warp_options={"target": "lines", "keep_plain": False},
                     **FAST)  # fmt: skip
    assert model.warp.n_steps > 0 and model.info["warp_target"] == "lines"


@pytest.mark.parametrize("options, match", [
    ({"steps_": 3}, r"unknown warp option"),
    ({"target": "circles"}, r"target must be one of reproduction, lines"),
    ({"margin": 1.0}, r"warp option margin must be a number in \(0, 1\)"),
    ({"margin": 0}, r"warp option margin"),
    ({"steps": -1}, r"warp option steps must be an integer >= 0"),
    ({"steps": 2.5}, r"warp option steps"),
    ({"betas": []}, r"betas must be a non-empty"),
    ({"betas": [0.5, 2.0]}, r"betas must be a sequence of numbers in \(0, 1\]"),
    ({"betas": 3}, r"betas must be a sequence"),
    ({"keep_plain": "yes"}, r"keep_plain must be True or False"),
    ({"select_by_probe": 1}, r"select_by_probe must be True or False"),
    ({"refit_passed_over": "no"}, r"refit_passed_over must be True or False"),
    ({"min_singular_value": 1.0}, r"min_singular_value must be a number in \[0, 1\)"),
    ({"min_singular_value": -0.1}, r"min_singular_value"),
    ({"refit_rate": 0.5}, r"warp option refit_rate must be a finite number >= 1"),
    ({"refit_rate": float("inf")}, r"refit_rate"),
    ({"pursuit_tries": 0}, r"warp option pursuit_tries must be a positive integer"),
    ({"pursuit_halvings": -1}, r"warp option pursuit_halvings must be an integer >= 0"),
    ({"sample_every": 0}, r"warp option sample_every must be a positive integer"),
    ({"threads": 0}, r"warp option threads must be a positive integer"),
    ({"threads": 1.5}, r"warp option threads"),
    ("fast", r"expected warp options as a dict"),
])  # fmt: skip
def test_bad_warp_options_are_refused_before_fitting(options, match):
    with pytest.raises(ParameterError, match=match):
        cdsp.fit(spiral_demonstrations(2, n_samples=60), method="cdsp-warp", warp_options=options)


def test_warp_options_apply_to_cdsp_warp_only():
    with pytest.raises(ParameterError, match="warp_options apply to method 'cdsp-warp' only"):
        cdsp.fit(spiral_demonstrations(2, n_samples=60), method="cdsp", warp_options={"steps": 3})


def test_the_options_round_trip_as_json_values():
    options = WarpOptions.from_value({"steps": 7, "betas": (0.5, 1.0)})
    assert options.to_dict()["betas"] == [0.5, 1.0]
    assert WarpOptions.from_value(options.to_dict()) == options


def test_orientation_and_pose_fits_refuse_cdsp_warp_before_fitting(pose_demos):
    from cdsp.learn.orientation import fit_orientation
    from cdsp.learn.pose import fit_pose

    for fitter in (fit_orientation, fit_pose):
        with pytest.raises(ParameterError, match="'cdsp-warp' learns position primitives only"):
            fitter(pose_demos, method="cdsp-warp")


def test_a_failed_latent_fit_keeps_the_plain_field(monkeypatch):
    from cdsp.exceptions import SolverError
    from cdsp.learn.warp import fit as warp_fit

    calls = []
    real = warp_fit.fit_constant_metric

    def latent_fits_fail(*args, **kwargs):  # the first call is the plain field's, the others latent fits
        calls.append(1)
        if len(calls) >= 2:
            raise SolverError("IPOPT did not converge (forced by the test)", status="forced", iterations=0)
        return real(*args, **kwargs)

    monkeypatch.setattr(warp_fit, "fit_constant_metric", latent_fits_fail)
    demos = spiral_demonstrations(2, n_samples=60)
    model = cdsp.fit(demos, method="cdsp-warp", warp_options={"keep_plain": True}, **FAST)
    assert model.info["selected"] == "plain" and "forced by the test" in model.info["latent_fit_error"]
    calls.clear()
    with pytest.raises(SolverError, match="forced"):
        cdsp.fit(demos, method="cdsp-warp", warp_options={"keep_plain": False}, **FAST)


def test_every_candidate_is_scored_and_the_least_area_wins():
    demos = bent_demonstrations()
    model = cdsp.fit(demos, method="cdsp-warp", **FAST)
    seas = model.info["candidates"]
    assert set(seas) <= {"plain", "plain, trajectory", "warped from plain", "warped from plain, trajectory"}
    assert {"plain", "warped from plain"} <= set(seas) and len(seas) >= 3
    # the least area among the candidates that reach the goal in time (here the least fails the probe)
    passed_over = {c["candidate"] for c in model.info.get("slow_candidates", [])}
    in_time = {label: sea for label, sea in seas.items() if label not in passed_over}
    assert model.info["selected_candidate"] == min(in_time, key=in_time.get)
    assert model.info["reproduction_sea_scaled"] == min(in_time.values())
    judged_alone = cdsp.fit(demos, method="cdsp-warp", warp_options={"select_by_probe": False, "refit_rate": 1.0}, **FAST)
    assert judged_alone.info["selected_candidate"] == min(seas, key=seas.get)
    # without the trajectory problem: the plain field and its warp only (cdsp-warp before the trajectory problem)
    earlier = cdsp.fit(demos, method="cdsp-warp", warp_options={"trajectory_weight": 0.0}, **FAST)
    assert set(earlier.info["candidates"]) == {"plain", "warped from plain"}
    assert min(seas.values()) <= min(earlier.info["candidates"].values())


def test_a_candidate_too_slow_to_reach_the_goal_is_passed_over(monkeypatch):
    """Candidates are tried by training SEA; one whose reproductions are not near the goal after 5 lengths is skipped."""
    from cdsp.learn.record import FitRecord
    from cdsp.learn.warp import fit as warp_fit

    finals = {"fast": 1e-9, "slow": 1e-2, "slower": 1.0}
    monkeypatch.setattr(warp_fit, "_final_distance", lambda model, data: finals[model])
    monkeypatch.setattr(warp_fit, "probe_distance", lambda model, data: 0.0)
    record = FitRecord({}, lambda message: None, 0.0)
    chosen = warp_fit._least_error_that_converges([("slow", "slow", 0.1), ("fast", "fast", 0.2)], None, record)
    assert chosen[0] == "fast" and record.info["slow_candidates"][0]["candidate"] == "slow"
    record = FitRecord({}, lambda message: None, 0.0)
    assert warp_fit._least_error_that_converges([("slower", "slower", 0.3), ("slow", "slow", 0.1)], None,
                                                record)[0] == "slow"  # none in time: the least SEA  # fmt: skip


def test_the_final_distance_of_a_fitted_field_is_small(multi_models_3):
    from cdsp.learn.training_data import TrainingData
    from cdsp.learn.warp import fit as warp_fit

    data = TrainingData.from_demonstrations(multi_models_3[:2])
    model = cdsp.fit(multi_models_3[:2], method="cdsp")
    assert warp_fit._final_distance(model, data) < warp_fit.CONVERGED


def test_probe_directions_surround_the_goal():
    from cdsp.learn.warp.fit import _probe_directions

    for dim, count in ((2, 16), (3, 98), (5, 10)):
        directions = _probe_directions(dim)
        assert directions.shape == (count, dim)
        np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
        np.testing.assert_allclose(directions.mean(axis=0), 0.0, atol=1e-12)  # every direction and its opposite


def test_the_probe_sees_a_field_too_slow_to_reach_the_goal_in_time():
    """The fitted field reaches the goal from every probe start; the same mixture made slow everywhere does not."""
    from types import SimpleNamespace

    from cdsp.learn.training_data import TrainingData
    from cdsp.learn.warp import fit as warp_fit

    demos = spiral_demonstrations(2, n_samples=120)
    data = TrainingData.from_demonstrations(demos)
    model = cdsp.fit(demos, method="cdsp", **FAST)
    assert warp_fit.probe_distance(model, data) < warp_fit.CONVERGED
    slow = SimpleNamespace(mixture=model.mixture, a=np.full_like(np.asarray(model.a), 0.0) - 1e-3 * np.eye(2))
    assert warp_fit.probe_distance(slow, data) > warp_fit.CONVERGED


def test_a_candidate_that_fails_the_probe_is_passed_over(monkeypatch):
    """With select_by_probe (the default) a candidate must also pass the probe; if none does, the first in time."""
    from cdsp.learn.record import FitRecord
    from cdsp.learn.warp import fit as warp_fit

    probes = {"best": 0.5, "next": 1e-6, "third": 1e-6}
    monkeypatch.setattr(warp_fit, "_final_distance", lambda model, data: 1e-9)
    monkeypatch.setattr(warp_fit, "probe_distance", lambda model, data: probes[model])
    candidates = [("third", "third", 0.3), ("best", "best", 0.1), ("next", "next", 0.2)]
    record = FitRecord({}, lambda message: None, 0.0)
    assert warp_fit._least_error_that_converges(candidates, None, record)[0] == "next"
    assert record.info["slow_candidates"] == [{"candidate": "best", "probe_distance_scaled": 0.5}]
    record = FitRecord({}, lambda message: None, 0.0)
    assert warp_fit._least_error_that_converges(candidates, None, record, by_probe=False)[0] == "best"
    probes.update(next=0.2, third=0.3)
    record = FitRecord({}, lambda message: None, 0.0)
    assert warp_fit._least_error_that_converges(candidates, None, record)[0] == "best"  # none passes: least SEA in time
    assert [s["candidate"] for s in record.info["slow_candidates"]] == ["next", "third"]  # "best" is returned


def test_a_model_that_fails_the_probe_is_refitted_at_a_faster_rate(monkeypatch):
    from cdsp.learn.warp import fit as warp_fit

    rates = []
    real = warp_fit._fit_at_rate

    def spy(data, options, record):
        rates.append(options.solver.gamma)
        return real(data, options, record)

    monkeypatch.setattr(warp_fit, "_fit_at_rate", spy)
    monkeypatch.setattr(warp_fit, "probe_distance", lambda model, data: 1.0 / model.gamma**8)  # gamma 1 fails, 2: 4e-3
    demos = spiral_demonstrations(2, n_samples=60)
    model = cdsp.fit(demos, method="cdsp-warp", **FAST)  # the default refit_rate: 2
    assert rates == [1.0, 2.0] and model.gamma == 2.0 and model.info["gamma"] == 2.0
    probe = model.info["probe"]
    assert probe["kept"] == "refit" and probe["refit_gamma"] == 2.0 and probe["distance_scaled"] == 1.0
    assert model.info["hyper_parameters"]["gamma"] == 1.0 and model.certified  # as asked: with refit_rate, reproducible
    assert 0 < probe["first_fit_s"] <= model.info["fit_s"]
    assert WarpedPrimitive.from_dict(model.to_dict()).gamma == 2.0  # its certificate holds at gamma 2 on load
    rates.clear()
    first = cdsp.fit(demos, method="cdsp-warp", warp_options={"refit_rate": 1.0}, **FAST)  # never refitted, reported
    assert rates == [1.0] and first.gamma == 1.0 and "refit_gamma" not in first.info["probe"]
    assert first.info["probe"]["distance_scaled"] == 1.0


@pytest.mark.parametrize("refit_sea, kept, passed_over, said", [
    (0.4, "refit", ["warped from plain"], "the warped from plain field, with less training error, failed the probe"),
    (0.6, "first", ["warped from plain", "plain"], "the warped from plain, plain fields, with less training error, failed"),
])  # fmt: skip
def test_a_model_chosen_over_a_candidate_that_failed_the_probe_is_refitted_at_a_faster_rate(monkeypatch, refit_sea, kept,
                                                                                            passed_over, said):  # fmt: skip
    """The returned model passes the probe, but a candidate with less training error failed it: the refit at twice
    gamma is kept if it passes the probe with less training error than the first model."""
    from cdsp.learn.warp import fit as warp_fit

    real, rates = warp_fit._fit_at_rate, []

    def passed_over_then_refit(data, options, record):
        rates.append(options.solver.gamma)
        model, _ = real(data, options, record)
        if options.solver.gamma == 1.0:  # as if the selection had passed over a better candidate
            record.info["slow_candidates"] = [{"candidate": name, "probe_distance_scaled": 2e-3} for name in passed_over]
        sea = 0.5 if options.solver.gamma == 1.0 else refit_sea
        return WarpedPrimitive(latent=model.latent, warp=model.warp, info={**model.info, "reproduction_sea_scaled": sea}), 1e-9

    monkeypatch.setattr(warp_fit, "_fit_at_rate", passed_over_then_refit)
    lines = []
    model = cdsp.fit(spiral_demonstrations(2, n_samples=60), method="cdsp-warp", progress=lines.append, **FAST)
    probe = model.info["probe"]
    assert rates == [1.0, 2.0] and probe["kept"] == kept and probe["refit_for"] == passed_over
    assert model.gamma == (2.0 if kept == "refit" else 1.0) and model.certified
    assert any(said in line for line in lines)
    rates.clear()
    off = cdsp.fit(spiral_demonstrations(2, n_samples=60), method="cdsp-warp", warp_options={"refit_passed_over": False},
                   **FAST)  # fmt: skip
    assert rates == [1.0] and off.gamma == 1.0 and "refit_gamma" not in off.info["probe"]


def test_a_refit_that_ends_farther_keeps_the_first_model(monkeypatch):
    from cdsp.learn.warp import fit as warp_fit

    monkeypatch.setattr(warp_fit, "probe_distance", lambda model, data: 0.1 * model.gamma)
    model = cdsp.fit(spiral_demonstrations(2, n_samples=60), method="cdsp-warp", warp_options={"refit_rate": 3.0},
                     **FAST)  # fmt: skip
    assert model.gamma == 1.0 and model.info["probe"]["kept"] == "first" and model.info["probe"]["refit_gamma"] == 3.0 and model.info["gamma"] == 1.0


def test_a_refit_that_fails_keeps_the_first_model_and_says_why(monkeypatch):
    from cdsp.exceptions import SolverError
    from cdsp.learn.warp import fit as warp_fit

    real, calls = warp_fit._fit_at_rate, []

    def second_fails(data, options, record):
        calls.append(options.solver.gamma)
        if len(calls) == 2:
            raise SolverError("IPOPT did not converge (forced by the test)", status="forced", iterations=0)
        return real(data, options, record)

    monkeypatch.setattr(warp_fit, "_fit_at_rate", second_fails)
    monkeypatch.setattr(warp_fit, "probe_distance", lambda model, data: float("inf"))  # and a run that overflowed
    model = cdsp.fit(spiral_demonstrations(2, n_samples=60), method="cdsp-warp", warp_options={"refit_rate": 2.0},
                     **FAST)  # fmt: skip
    probe = model.info["probe"]
    assert calls == [1.0, 2.0] and model.gamma == 1.0 and probe["kept"] == "first"
    assert "forced by the test" in probe["refit_error"] and probe["distance_scaled"] is None  # strict JSON


def _model_without_timings(model) -> str:
    """The model file's JSON, in its order, without timings (all two fits may differ in)."""
    import json

    from cdsp.bench.journal import without_timing

    return json.dumps(without_timing(model.to_dict()))


def test_the_two_bases_in_two_threads_give_the_same_model_and_log(monkeypatch):
    import re
    import threading

    from cdsp.learn.warp import fit as warp_fit

    demos = bent_demonstrations()
    logs, callers, asked = {1: [], 2: []}, set(), []
    real = warp_fit.side_by_side
    monkeypatch.setattr(warp_fit, "side_by_side", lambda tasks, log, threads: asked.append(threads) or real(tasks, log, threads))

    def progress(threads):
        def line(message):
            callers.add(threading.current_thread().name)
            logs[threads].append(re.sub(r"\d+\.\d+ s\b", "s", message))  # the same lines; only the seconds differ
        return line

    models = {threads: cdsp.fit(demos, method="cdsp-warp", warp_options={"threads": threads}, progress=progress(threads),
                                **FAST) for threads in (1, 2)}  # fmt: skip
    half = len(asked) // 2  # the option reaches every fit (a refit too)
    assert asked and asked == [1] * half + [2] * half
    assert set(models[1].info["candidates"]) == {"plain", "plain, trajectory", "warped from plain",
                                                 "warped from plain, trajectory"}  # both branches ran  # fmt: skip
    assert _model_without_timings(models[1]) == _model_without_timings(models[2])  # bit for bit, in the same order
    assert logs[1] == logs[2] and callers == {threading.main_thread().name}


def test_side_by_side_keeps_the_order_of_results_log_lines_and_errors():
    import threading
    import time

    from threadpoolctl import threadpool_info, threadpool_limits

    from cdsp.learn.warp.fit import side_by_side

    lines, seen, finished = [], [], []

    def task(name, fails=False, steps=1):
        def run(log):
            seen.append(threading.current_thread().name)
            log(f"{name} started")
            if fails:
                raise RuntimeError(f"{name} failed")
            for _ in range(steps - 1):
                time.sleep(0.01)
                log(f"{name} working")
            log(f"{name} done")
            finished.append(name)
            return name

        return run

    assert side_by_side([task("a"), task("b")], lines.append, 2) == ["a", "b"]
    assert lines == ["a started", "a done", "b started", "b done"] and len(set(seen)) == 2
    lines.clear()
    with pytest.raises(RuntimeError, match="b failed"):
        side_by_side([task("a"), task("b", fails=True)], lines.append, 2)
    assert lines == ["a started", "a done", "b started"]
    lines.clear(), finished.clear()
    with pytest.raises(RuntimeError, match="a failed"):  # the first error in order; the other stopped and dropped
        side_by_side([task("a", fails=True), task("b", steps=500)], lines.append, 2)
    assert lines == ["a started"] and finished == []
    seen.clear()
    assert side_by_side([task("a"), task("b")], lines.append, 1) == ["a", "b"] and len(set(seen)) == 1

    def openmp_threads(log):  # the helper thread keeps the caller's one OpenMP thread
        import sklearn.cluster  # noqa: F401  (loads OpenMP)

        return sorted({info["num_threads"] for info in threadpool_info() if info["user_api"] == "openmp"})

    with threadpool_limits(limits=1):
        assert side_by_side([openmp_threads, openmp_threads], lines.append, 2) == [[1], [1]]
