"""The robottasks benchmark on one task (skipped when the shared data folder is absent)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cdsp.bench.journal import without_timing
from cdsp.bench.robottasks import format_table, run_robottasks_benchmark
from cdsp.cli import main
from cdsp.exceptions import DemonstrationError

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "robottasks"


@pytest.mark.skipif(not DATA.is_dir(), reason=f"robottasks data not found at {DATA}")
def test_one_task_holdout_converges_and_is_recorded(tmp_path):
    document = run_robottasks_benchmark(DATA, tasks=["openbox"], protocols=["holdout"], out_dir=tmp_path, jobs=1,
                                        progress=False, fit_options={"n_components": 3})  # fmt: skip
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["summary"] == document["summary"]
    for record in saved["results"]:
        assert "error" not in record, record
        assert record["converged"], record
        assert record["n_test"] == 3
        assert 0 < record["sea"] < 1000 and 0 < record["ori_err"] < 1.0
        assert 0 < record["ori_path_err"] <= record["ori_err"]
    assert "SE(3) LPV-DS" in format_table(saved["results"])
    assert (tmp_path / "errors.png").exists()


def test_missing_or_empty_data_folder_is_a_clear_error(tmp_path):
    with pytest.raises(DemonstrationError, match="no recordings"):
        run_robottasks_benchmark(tmp_path, progress=False)
    with pytest.raises(DemonstrationError, match="no such folder"):
        run_robottasks_benchmark(tmp_path / "missing", progress=False)
    with pytest.raises(DemonstrationError, match="no such file"):
        run_robottasks_benchmark(tmp_path, tasks=["pouring"], progress=False)


@pytest.mark.skipif(not DATA.is_dir(), reason=f"robottasks data not found at {DATA}")
def test_a_recording_under_another_name_is_a_task_without_anchors(tmp_path):
    """A copy of openbox.npy named my_task: found by default, scored as openbox is, with no LPV-DS row."""
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(DATA / "openbox.npy", data / "openbox.npy")
    shutil.copy(DATA / "openbox.npy", data / "my_task.npy")
    document = run_robottasks_benchmark(data, methods=["dmp"], protocols=["holdout"], jobs=1, progress=False)
    assert document["config"]["tasks"] == ["openbox", "my_task"]
    known, copy = document["results"]
    assert {**copy, "task": "openbox", "fit_s": 0} == {**known, "fit_s": 0}
    chosen = run_robottasks_benchmark(data, tasks=["my_task"], methods=["dmp"], protocols=["holdout"], jobs=1, progress=False)
    assert [r["task"] for r in chosen["results"]] == ["my_task"]
    table = format_table([{**copy, "method": "cdsp"}])
    assert "my_task" in table and "LPV-DS" not in table


def test_holdout_needs_more_demonstrations_than_it_trains_on(tmp_path, capsys):
    rng = np.random.default_rng(0)
    poses = np.concatenate([np.cumsum(rng.normal(size=(5, 20, 3)), axis=1), np.tile([1.0, 0, 0, 0], (5, 20, 1))], axis=2)
    np.save(tmp_path / "five.npy", poses)
    with pytest.raises(DemonstrationError, match="holds 5"):
        run_robottasks_benchmark(tmp_path, progress=False)
    assert main(["bench", "robottasks", "--data", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.rstrip().endswith("(fix with --protocols)")


@pytest.mark.slow
@pytest.mark.skipif(not DATA.is_dir(), reason=f"robottasks data not found at {DATA}")
def test_results_do_not_depend_on_the_machines_load(busy_cores):
    """One task on an idle and on a busy machine: the same results, timing fields aside."""
    run = dict(tasks=["openbox"], methods=["cdsp"], protocols=["holdout"], jobs=1, progress=False,
               fit_options={"n_components": 3})  # fmt: skip
    idle = run_robottasks_benchmark(DATA, **run)
    with busy_cores():
        busy = run_robottasks_benchmark(DATA, **run)
    assert without_timing(busy) == without_timing(idle)


def test_a_run_whose_every_fit_failed_draws_no_figure(tmp_path):
    """Failed records (with ``"error"``) are not drawn; when none succeeded there is no errors.png, and no crash."""
    from cdsp.bench.robottasks import write_figures

    failed = {"results": [{"task": "mine", "protocol": "all", "method": m, "error": "fit failed"} for m in ("cdsp", "dmp")]}
    assert write_figures(failed, tmp_path) == []
    assert not (tmp_path / "errors.png").exists()
    one = {"task": "mine", "protocol": "holdout", "method": "cdsp", "sea": 1.0, "ori_err": 0.1}
    assert write_figures({"results": [*failed["results"], one]}, tmp_path) == [tmp_path / "errors.png"]
