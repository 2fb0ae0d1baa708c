"""benchmarks/warp_selection.py: leave-one-out folds, on the holdout training demonstrations or on all 7."""

import json

import numpy as np
import pytest

from tests.conftest import benchmark_script


def _write(folder, part, protocol, rows):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"loo{part}.json").write_text(json.dumps({"protocol": protocol, "configs": {}, "results": rows}))


def _row(shape, config, loo, all_sea=None):
    row = {"shape": shape, "config": config, "loo_sea": loo, "mean_loo_sea": float(np.mean(loo)), "fit_s": [1.0]}
    return row if all_sea is None else {**row, "all_sea": all_sea}


def test_each_motion_takes_the_configuration_its_own_folds_score_lowest(tmp_path):
    script = benchmark_script("warp_selection")
    _write(tmp_path, "_a", script.PROTOCOLS["all"], [
        _row("GShape", "a", [300.0, 320.0], all_sea=260.0), _row("GShape", "b", [290.0, 310.0], all_sea=250.0),
    ])  # fmt: skip
    _write(tmp_path, "_b", script.PROTOCOLS["all"], [
        _row("CShape", "a", [100.0, 120.0], all_sea=190.0), _row("CShape", "b", [200.0, 220.0], all_sea=170.0),
    ])  # fmt: skip
    choice = script.own_folds_choice(tmp_path)
    assert {shape: entry["chosen"] for shape, entry in choice.items()} == {"CShape": "a", "GShape": "b"}
    # what protocol all gives the chosen configuration, not the least protocol-all score
    assert choice["CShape"]["all_sea"] == 190.0 and choice["GShape"]["all_sea"] == 250.0

    assert script.main(["--out", str(tmp_path), "--summarize"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["own_folds_choice"]["CShape"]["chosen"] == "a"
    assert summary["configs"]["a"]["mean_loo_sea"] == pytest.approx(np.mean([310.0, 110.0]))


def test_folds_of_the_holdout_training_demonstrations_have_no_per_motion_choice(tmp_path):
    script = benchmark_script("warp_selection")
    _write(tmp_path, "", script.PROTOCOLS["holdout-training"], [_row("Line", "a", [1.0, 2.0])])
    assert script.own_folds_choice(tmp_path) == {}
    assert script.main(["--out", str(tmp_path), "--summarize"]) == 0
    assert set(json.loads((tmp_path / "summary.json").read_text())) == {"a"}


def test_a_file_of_the_other_split_is_not_resumed(tmp_path, capsys):
    script = benchmark_script("warp_selection")
    _write(tmp_path, "", script.PROTOCOLS["holdout-training"], [_row("Line", "cdsp", [1.0, 2.0])])
    with pytest.raises(SystemExit) as exc:
        script.main(["--out", str(tmp_path), "--demonstrations", "all", "--shapes", "Line", "--configs", "cdsp"])
    assert exc.value.code == 2
    assert "holds folds of another split" in capsys.readouterr().err


def test_summarizing_an_empty_folder_is_an_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        benchmark_script("warp_selection").main(["--out", str(tmp_path), "--summarize"])
    assert exc.value.code == 2
    assert "nothing to summarize" in capsys.readouterr().err


def test_folds_of_all_demonstrations_score_protocol_all_too(tmp_path):
    script = benchmark_script("warp_selection")
    assert script.main(["--out", str(tmp_path), "--demonstrations", "all", "--shapes", "Line", "--configs", "cdsp"]) == 0
    saved = json.loads((tmp_path / "loo.json").read_text())
    assert saved["protocol"] == script.PROTOCOLS["all"]
    (row,) = saved["results"]
    assert len(row["loo_sea"]) == 7 and all(np.isfinite(row["loo_sea"]))
    assert 0 < row["all_sea"] < np.inf
