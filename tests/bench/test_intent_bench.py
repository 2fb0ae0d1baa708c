"""``cdsp bench intent`` on a handful of reaches."""

import argparse
import json

import pytest

from cdsp.bench import intent
from cdsp.bench.commands import register_intent
from cdsp.bench.journal import without_timing
from cdsp.exceptions import ParameterError


def test_quick_intent_benchmark_writes_results_and_figure(tmp_path, capsys):
    """The quick run exits 0, prints the table and writes results.json and the figure."""
    parser = argparse.ArgumentParser()
    register_intent(parser.add_subparsers(dest="suite"))
    args = parser.parse_args(["intent", "--quick", "--out", str(tmp_path), "-q"])
    assert args.handler(args) == 0
    document = json.loads((tmp_path / "results.json").read_text())
    assert document["synthetic"] is True
    assert set(document["results"]) == {"exp1", "exp2", "gradem_exp1_subset"}
    assert {"anie_full_online", "anie_full_rise", "anie_full_shared"} <= set(document["results"]["exp2"])
    ident = document["identification_error_exp2"]
    assert all(ident[k] > 0 for k in ("offline", "anie_full_online", "anie_full_rise"))
    for entry in document["results"]["exp1"].values():
        assert 0 <= entry["sc2"] <= entry["n"] and len(entry["accuracy_vs_observed"]) == 21
    assert (tmp_path / "accuracy_vs_observed.png").stat().st_size > 1000
    assert "SC1" in capsys.readouterr().out


def test_quick_run_does_not_depend_on_the_machines_load(busy_cores):
    """The same seed on an idle and on a busy machine gives the same results, timing fields aside."""
    idle = intent.run_intent_benchmark(None, quick=True, jobs=1, figures=False, progress=False)
    with busy_cores():
        busy = intent.run_intent_benchmark(None, quick=True, jobs=1, figures=False, progress=False)
    assert without_timing(busy) == without_timing(idle)
    assert idle["complete"] and idle["results"]["exp1"]["anie_full"]["n"] == intent.QUICK_COUNTS["exp1"]


def test_a_resumed_run_reruns_only_the_missing_tasks_and_gives_the_same_results(tmp_path):
    """Task files of a stopped run (two of them missing) are reused; the results equal a whole run's."""
    whole = intent.run_intent_benchmark(tmp_path, quick=True, jobs=1, figures=False, progress=False)
    tasks = tmp_path / "tasks"
    (tasks / "exp2.anie_full_online.json").unlink()
    (tasks / "gradem.gradem.json").unlink()
    kept = (tasks / "exp1.gmm.json").read_text()
    resumed = intent.run_intent_benchmark(tmp_path, quick=True, jobs=1, figures=False, progress=False, resume=True)
    assert without_timing(resumed) == without_timing(whole)
    assert (tasks / "exp1.gmm.json").read_text() == kept and (tasks / "gradem.gradem.json").is_file()
    with pytest.raises(ParameterError, match="seed: 0 there, 1 now"):
        intent.run_intent_benchmark(tmp_path, quick=True, seed=1, jobs=1, figures=False, progress=False, resume=True)
