"""benchmarks/warp_threads.py: cdsp-warp with one thread and with two, the same model required."""

import json
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from tests.conftest import benchmark_script


def _model(candidates, a, vectors, selected="warped from plain"):
    return SimpleNamespace(info={"candidates": candidates, "selected_candidate": selected}, latent=SimpleNamespace(a=a),
                           warp=SimpleNamespace(vectors=vectors))  # fmt: skip


def test_models_differing_anywhere_are_not_the_same():
    same_model = benchmark_script("warp_threads")._same_model
    a, v = np.ones((2, 2, 2)), np.zeros((3, 2))
    base = _model({"plain": 0.1}, a, v)
    assert same_model(base, _model({"plain": 0.1}, a.copy(), v.copy()))
    assert not same_model(base, _model({"plain": 0.1 + 1e-16}, a, v))
    assert not same_model(base, _model({"plain": 0.1}, a, v, selected="plain"))
    assert not same_model(base, _model({"plain": 0.1}, a + np.finfo(float).eps, v))
    assert not same_model(base, _model({"plain": 0.1}, a, np.zeros((4, 2))))


@pytest.mark.slow
def test_one_motion_both_ways(tmp_path, monkeypatch):
    out = tmp_path / "threads.json"
    monkeypatch.setattr(sys, "argv", ["warp_threads.py", "--shapes", "Line", "--out", str(out)])
    benchmark_script("warp_threads").main()
    result = json.loads(out.read_text())
    assert result["summary"]["same_models"] and [m["shape"] for m in result["motions"]] == ["Line"]
    assert result["motions"][0]["warp_2_threads_s"] > 0
