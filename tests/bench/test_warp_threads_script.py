"""benchmarks/warp_threads.py: cdsp-warp with one thread and with two, the same model required."""

import json
import sys
from types import SimpleNamespace

import pytest

from tests.conftest import benchmark_script


def _model(**info):
    return SimpleNamespace(to_dict=lambda: {"kind": "position-warp", "warp": {"vectors": [[0.0, 1.0]]},
                                            "info": {"candidates": {"plain": 0.1}, **info}})  # fmt: skip


def test_models_differing_anywhere_but_in_timings_are_not_the_same():
    same_model = benchmark_script("warp_threads")._same_model
    base = _model(fit_s=1.0, hyper_parameters={"warp": {"steps": 100}})
    assert same_model(base, _model(fit_s=2.5, match_s=0.3, hyper_parameters={"warp": {"steps": 100}}))
    assert not same_model(base, _model(fit_s=1.0, hyper_parameters={"warp": {"steps": 99}}))
    assert not same_model(base, _model(fit_s=1.0, selected="plain", hyper_parameters={"warp": {"steps": 100}}))
    moved = SimpleNamespace(to_dict=lambda: {**base.to_dict(), "warp": {"vectors": [[0.0, 1.0 + 1e-16 * 4]]}})
    assert not same_model(base, moved)


@pytest.mark.slow
def test_one_motion_both_ways(tmp_path, monkeypatch):
    out = tmp_path / "threads.json"
    monkeypatch.setattr(sys, "argv", ["warp_threads.py", "--shapes", "Line", "--out", str(out)])
    benchmark_script("warp_threads").main()
    result = json.loads(out.read_text())
    assert result["summary"]["same_models"] and [m["shape"] for m in result["motions"]] == ["Line"]
    assert result["motions"][0]["warp_2_threads_s"] > 0
