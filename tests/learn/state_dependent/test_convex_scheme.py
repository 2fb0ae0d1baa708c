"""Tests of cdsp.learn.state_dependent.convex_scheme: the trust-region loop of convex steps and its budgets."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import cdsp
from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.certificates.region import Box
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.learn.options import StateDependentOptions
from cdsp.learn.state_dependent import convex_scheme, convex_step

FAST = dict(n_components=3, refine_samples=100, refine_iterations=10)
SD_CONVEX = dict(demo_points=40, region_points=32, spare_points=16, check_per_axis=40, max_solves=6, pool_points=1024)


def _convex_stage(model) -> dict:
    """The convex scheme on the region (not its second pass on the tight box)."""
    (stage,) = [s for s in model.info["stages"] if s["problem"] == "convex sequential" and s.get("box") != "tight"]
    return stage


def _without_timings(model, path) -> str:
    """The saved model's JSON without its timing fields ("seconds", "fit_s", "solve_s" at any depth)."""

    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in ("seconds", "fit_s", "solve_s")}
        return [strip(v) for v in value] if isinstance(value, list) else value

    cdsp.save(model, path)
    return json.dumps(strip(json.loads(path.read_text())), sort_keys=True)


def test_convex_fit_is_certified_on_the_grid_and_never_worse(spiral2d):
    """Convex steps are verified on the grid; the selection is the least training SEA, never worse than constant M."""
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    stage = _convex_stage(p)
    assert stage["rounds"] and 1 <= stage["iterations"] <= SD_CONVEX["max_solves"]
    assert all(r["passed"] for r in stage["rounds"] if r.get("accepted"))
    assert p.certified_margin < 0 and p.verify()["margin"] == pytest.approx(p.certified_margin)
    constant = cdsp.fit(spiral2d, method="cdsp-sd", sd_options={**SD_CONVEX, "convex_steps": 0}, **FAST)
    assert constant.info["selected"].endswith("(constant M)") and not constant.info["state_dependent"]
    assert not any(s["problem"] == "convex sequential" for s in constant.info["stages"])
    assert p.info["reproduction_sea_scaled"] <= constant.info["reproduction_sea_scaled"] + 1e-12


def test_a_convex_step_failing_the_exact_condition_is_refused(spiral2d, monkeypatch):
    """Steps that break the condition (towards -10 A_k) are refused by the exact check, never selected."""
    real = convex_step.joint_step

    def broken(*args, **kwargs):
        a, metrics, status, seconds = real(*args, **kwargs)
        return (None if a is None else -10.0 * a), metrics, status, seconds  # even a quarter step is unstable

    monkeypatch.setattr(convex_step, "joint_step", broken)
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    stage = _convex_stage(p)
    assert stage["rounds"] and not any(r.get("accepted") for r in stage["rounds"])
    assert all(r["step_weight"] == pytest.approx(1e-2 * 4**i) for i, r in enumerate(stage["rounds"]))  # trust region
    assert p.info["selected"].endswith("(constant M)") and p.certified_margin < 0


def test_a_step_the_grid_check_refuses_is_not_a_candidate(spiral2d, monkeypatch):
    """A step that meets the condition on the sample and pool but fails the dense grid is refused, never returned."""
    real = convex_scheme.certificate

    def failing(*args, **kwargs):
        return {**real(*args, **kwargs), "margin": 1.0}

    monkeypatch.setattr(convex_scheme, "certificate", failing)
    p = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    stage = _convex_stage(p)
    checked = [r for r in stage["rounds"] if "passed" in r]
    assert checked and not any(r["passed"] or r["accepted"] for r in checked)
    assert stage["status"] == "none certified" and p.info["selected"].endswith("(constant M)")


def test_background_component_keeps_the_constant_certificate():
    """The broad component added at the goal leaves every LMI of the base's constant metric satisfied."""
    rng = np.random.default_rng(6)
    mixture = GaussianMixture(np.ones(3) / 3, rng.normal(size=(3, 2)), np.array([np.eye(2) * 0.3] * 3))
    base = convex_scheme.ConvexBase("b", mixture, np.repeat(-np.eye(2)[None], 3, 0), np.eye(2))
    out = convex_scheme.with_background(base, Box([-2.0, -2.0], [2.0, 2.0]), 1.0, StateDependentOptions())
    assert out.mixture.n_components == 4 and out.mixture.priors.sum() == pytest.approx(1.0)
    assert lmi_max_eigenvalue(out.a, out.metric, 1.0) < 0
    far = np.array([[1.9, -1.9]])
    assert out.mixture.responsibilities(far)[0, -1] > 0.5  # it dominates far from the components
    same = convex_scheme.with_background(base, Box([-2.0, -2.0], [2.0, 2.0]), 1.0,
                                         StateDependentOptions(background_prior=0.0))  # fmt: skip
    assert same.mixture is mixture and same.label == "b"


def test_the_convex_scheme_is_limited_by_solves_not_by_time(spiral2d, monkeypatch, tmp_path):
    """A machine 10x slower (a clock that runs 1 s per look) gets the same cdsp-sd model, byte for byte."""
    idle = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    clock = itertools.count(0.0, 1.0)
    monkeypatch.setattr(convex_scheme, "_now", lambda: next(clock))
    slow = cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    assert _convex_stage(slow)["iterations"] == _convex_stage(idle)["iterations"]
    assert _without_timings(slow, tmp_path / "slow.json") == _without_timings(idle, tmp_path / "idle.json")


def test_the_convex_schemes_safety_stop_is_an_error(spiral2d, monkeypatch):
    """Past convex_seconds the fit is refused with a SolverError naming the option, not cut short silently."""
    clock = itertools.count(0.0, 1000.0)
    monkeypatch.setattr(convex_scheme, "_now", lambda: next(clock))
    with pytest.raises(cdsp.SolverError, match="convex_seconds") as info:
        cdsp.fit(spiral2d, method="cdsp-sd", sd_options=SD_CONVEX, **FAST)
    assert info.value.status == "Maximum_WallTime_Exceeded"
