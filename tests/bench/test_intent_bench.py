"""``cdsp bench intent`` on a handful of reaches."""

import argparse
import json

from cdsp.bench import intent


def test_quick_intent_benchmark_writes_results_and_figure(tmp_path, capsys):
    """The quick run exits 0, prints the table and writes results.json and the figure."""
    parser = argparse.ArgumentParser()
    intent.register(parser.add_subparsers(dest="suite"))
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
