"""The robottasks benchmark on one task (skipped when the shared data folder is absent)."""

import json
from pathlib import Path

import pytest

from cdsp.bench.journal import without_timing
from cdsp.bench.robottasks import format_table, run_robottasks_benchmark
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


def test_missing_data_folder_is_a_clear_error(tmp_path):
    with pytest.raises(DemonstrationError, match="no such file"):
        run_robottasks_benchmark(tmp_path, progress=False)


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
