"""``cdsp bench intent`` on a handful of reaches."""

import argparse
import json

import pytest

from cdsp.bench import intent
from cdsp.bench.commands import register_intent
from cdsp.bench.journal import without_timing
from cdsp.exceptions import ParameterError

#: A small case for the repeated runs: one method of each kind (shared and per-goal E-step, RISE, RLS, G-MMIE).
SMALL = {"exp1": ["euclidean", "anie_seed", "anie_full"],
         "exp2": ["gmm", "anie_full", "anie_full_rise", "anie_full_rls", "gmmie_gaze"]}  # fmt: skip


@pytest.fixture
def small_case(monkeypatch):
    """The quick counts with fewer methods (the tasks run in this process: jobs=1)."""
    monkeypatch.setattr(intent, "_methods", lambda experiment: SMALL[experiment])


def _cli(*argv):
    parser = argparse.ArgumentParser()
    register_intent(parser.add_subparsers(dest="suite"))
    args = parser.parse_args(["intent", *map(str, argv)])
    return args.handler(args)


def test_quick_intent_benchmark_writes_results_tables_and_figure(tmp_path, capsys):
    """The quick run exits 0, prints the tables and writes results.json (seed tables, ablation, online learning) and the figure."""
    assert _cli("--quick", "--seeds", 1, "--seed", 3, "--out", tmp_path, "-q") == 0
    document = json.loads((tmp_path / "results.json").read_text())
    assert document["synthetic"] is True and document["config"]["seeds"] == [3]
    assert set(document["results"]) == {"exp1", "exp2", "gradem_exp1_subset"}
    assert set(document["per_seed"]) == {"3"}
    exp2 = document["results"]["exp2"]
    assert {"anie_seed_rise", "anie_full_rls", "anie_full_rise", "anie_full_rise_x03", "anie_full_rise_x01"} <= set(exp2)
    for entry in document["results"]["exp1"].values():
        assert entry["seeds"] == 1 and len(entry["sc1"]["per_seed"]) == 1 and len(entry["accuracy_vs_observed"]) == 21
        assert 0 <= entry["sc2"]["mean"] <= entry["n"] and entry["sc1"]["sd"] == 0
    table = document["tables"]["table_2_6_1"]
    assert table["columns"][:4] == ["euclidean", "gmm", "anie_seed", "anie_full"]
    assert [r["row"] for r in table["rows"]] == ["No. of training sets", "No. of test sets", "No. of successful tests (SC1)",
                                                 "No. of successful tests (SC2)", "Average time of inference (sec.)"]
    assert [row["method"] for row in document["ablation_exp1"]] == list(intent.ABLATION)
    assert all(row["changes"] for row in document["ablation_exp1"])
    online = {row["method"]: row for row in document["online_learning_exp2"]["rows"]}
    rise = online["anie_full_rise"]
    assert rise["gain"] == 1.0 and rise["identifier_error"]["mean"] > 0 and len(rise["identifier_error_vs_observed"]) == 21
    assert online["anie_full"]["one_step_error_m_s"]["mean"] > 0 and "sc1_minus_offline" in online["anie_full_rls"]
    norm = document["per_seed"]["3"]["setup"]["normalisation"]
    assert len(norm["output"]) == len(norm["state"]) == 24 and all(r > 0 for r in norm["rate_1_per_s"])
    assert (tmp_path / "accuracy_vs_observed.png").stat().st_size > 1000
    out = capsys.readouterr().out
    assert "SC1" in out and "ablation" in out and "+-" in out


def test_bad_seed_counts_are_usage_errors(tmp_path, capsys):
    """--seeds 0 and a negative --seed are refused with a clear message (exit 2 through the CLI)."""
    from cdsp.cli import main

    assert main(["bench", "intent", "--seeds", "0", "--out", str(tmp_path)]) == 2
    assert "--seeds must be a positive number" in capsys.readouterr().err
    assert main(["bench", "intent", "--seed", "-1", "--out", str(tmp_path)]) == 2
    assert "--seed must be a non-negative integer" in capsys.readouterr().err
    with pytest.raises(ParameterError, match="seeds must be a positive integer"):
        intent.run_intent_benchmark(None, quick=True, seeds=0)


def test_a_repeated_run_gives_identical_json_whatever_the_load(small_case, busy_cores):
    """The same seeds on an idle and on a busy machine give the same document, timing fields aside."""
    idle = intent.run_intent_benchmark(None, quick=True, seeds=2, jobs=1, figures=False, progress=False)
    with busy_cores():
        busy = intent.run_intent_benchmark(None, quick=True, seeds=2, jobs=1, figures=False, progress=False)
    assert json.dumps(without_timing(busy), sort_keys=True) == json.dumps(without_timing(idle), sort_keys=True)
    assert idle["complete"] and idle["results"]["exp1"]["anie_full"]["n"] == intent.QUICK_COUNTS["exp1"]
    assert len(idle["results"]["exp1"]["anie_full"]["sc1"]["per_seed"]) == 2
    assert idle["per_seed"]["0"]["exp1"] != idle["per_seed"]["1"]["exp1"]  # the seeds are different replicates


def test_a_resumed_run_reruns_only_the_missing_tasks_and_gives_the_same_results(small_case, tmp_path):
    """Task files of a stopped run (two of them missing) are reused; the results equal a whole run's."""
    whole = intent.run_intent_benchmark(tmp_path, quick=True, seeds=1, jobs=1, figures=False, progress=False)
    tasks = tmp_path / "tasks"
    (tasks / "s0.exp2.anie_full_rls.json").unlink()
    (tasks / "s0.gradem.gradem.json").unlink()
    kept = (tasks / "s0.exp2.gmm.json").read_text()
    resumed = intent.run_intent_benchmark(tmp_path, quick=True, seeds=1, jobs=1, figures=False, progress=False,
                                          resume=True)  # fmt: skip
    assert without_timing(resumed) == without_timing(whole)
    assert (tasks / "s0.exp2.gmm.json").read_text() == kept and (tasks / "s0.gradem.gradem.json").is_file()
    with pytest.raises(ParameterError, match="seeds: \\[0\\] there, \\[1\\] now"):
        intent.run_intent_benchmark(tmp_path, quick=True, seed=1, seeds=1, jobs=1, figures=False, progress=False,
                                    resume=True)  # fmt: skip
