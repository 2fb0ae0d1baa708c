"""The task journal: finished tasks on disk, resuming, earlier runs set aside, timing fields."""

import json

import numpy as np
import pytest

from cdsp.bench.journal import (
    Journal,
    run_identity,
    run_journaled,
    source_digest,
    without_timing,
)
from cdsp.bench.runner import BenchmarkInterrupted
from cdsp.exceptions import ParameterError

TASKS = ["a.x", "b.x", "c.x"]


def square(value):
    if value == "boom":
        raise RuntimeError("boom")
    return {"value": value, "square": value * value, "fit_s": 0.5}


def stored(task, result):
    if isinstance(result, BaseException):
        return {"task": task, "error": str(result)}, None
    return result, {"path": np.arange(3.0) * result["value"]}


def build(records):
    return {"results": records, "total": sum(r.get("square", 0) for r in records)}


def identity(**settings):
    return run_identity("toy", {"values": [1, 2, 3], **settings})


def run(out, *, resume=False, values=(1, 2, 3), jobs=1, **settings):
    journal = Journal(out, identity(**settings), TASKS, resume=resume, outputs=("figure_*.png",), progress=False)
    return journal, run_journaled(journal, square, [(v,) for v in values], build, store=stored, jobs=jobs,
                                  progress=False, desc="toy")  # fmt: skip


def test_each_finished_task_is_a_file_and_the_document_says_complete(tmp_path):
    journal, document = run(tmp_path)
    assert document["complete"] is True and document["missing"] == [] and document["total"] == 14
    assert json.loads((tmp_path / "results.json").read_text()) == document
    stored_task = json.loads((tmp_path / "tasks" / "b.x.json").read_text())
    assert stored_task["task"] == "b.x" and stored_task["record"]["square"] == 4
    assert np.array_equal(journal.arrays("c.x")["path"], [0.0, 3.0, 6.0])
    manifest = json.loads((tmp_path / "tasks" / "run.json").read_text())
    assert manifest["identity"]["benchmark"] == "toy" and manifest["identity"]["code"] == source_digest()


def test_resume_reuses_finished_tasks_and_gives_the_same_document(tmp_path):
    _, complete = run(tmp_path / "whole")
    first, _ = run(tmp_path / "part")
    (tmp_path / "part" / "tasks" / "b.x.json").unlink()  # as if stopped before b.x finished
    reused = json.loads((tmp_path / "part" / "tasks" / "a.x.json").read_text())
    journal, resumed = run(tmp_path / "part", resume=True)
    assert journal.n_reused == 2 and journal.resumed
    assert without_timing(resumed) == without_timing(complete)
    # a reused task is not run again: its file is the one written before
    assert json.loads((tmp_path / "part" / "tasks" / "a.x.json").read_text()) == reused


def test_resume_with_another_configuration_is_refused_naming_the_differences(tmp_path):
    run(tmp_path, method="cdsp")
    before = (tmp_path / "results.json").read_text()
    with pytest.raises(ParameterError, match=r"method: 'cdsp' there, 'seds' now.*without --resume"):
        Journal(tmp_path, identity(method="seds"), TASKS, resume=True, progress=False)
    with pytest.raises(ParameterError, match=r"extra: not set there, 1 now"):
        Journal(tmp_path, identity(method="cdsp", extra=1), TASKS, resume=True, progress=False)
    assert (tmp_path / "results.json").read_text() == before  # a refusal touches nothing


def test_resume_after_a_code_change_is_refused(tmp_path):
    run(tmp_path)
    manifest = tmp_path / "tasks" / "run.json"
    data = json.loads(manifest.read_text())
    data["identity"]["code"] = "0123456789abcdef"
    manifest.write_text(json.dumps(data))
    with pytest.raises(ParameterError, match=r"code \(digest of the cdsp source\): '0123456789abcdef' there"):
        Journal(tmp_path, identity(), TASKS, resume=True, progress=False)


def test_a_new_run_sets_the_earlier_one_aside_before_any_task(tmp_path):
    run(tmp_path, method="cdsp")
    (tmp_path / "figure_1.png").write_bytes(b"png")
    (tmp_path / "notes.txt").write_text("mine")
    journal = Journal(tmp_path, identity(method="seds"), TASKS, outputs=("figure_*.png",), progress=False)
    previous = tmp_path / "previous"
    assert json.loads((previous / "results.json").read_text())["complete"] is True
    assert (previous / "tasks" / "a.x.json").is_file() and (previous / "figure_1.png").is_file()
    assert not (tmp_path / "results.json").exists() and not (tmp_path / "figure_1.png").exists()
    assert sorted(p.name for p in journal.tasks_dir.iterdir()) == ["run.json"]
    assert (tmp_path / "notes.txt").read_text() == "mine"  # not the benchmark's: left alone


def test_resume_without_an_earlier_run_starts_a_new_one(tmp_path):
    journal, document = run(tmp_path, resume=True)
    assert journal.n_reused == 0 and document["complete"]


def test_an_interrupted_run_writes_what_finished(tmp_path, monkeypatch):
    """A stop after the first task: results.json lists it, says incomplete and names the rest."""

    def stop_after_first(function, tasks, *, on_result, **kwargs):
        on_result(0, function(*tasks[0]))
        raise BenchmarkInterrupted(2)

    monkeypatch.setattr("cdsp.bench.runner.run_tasks", stop_after_first)  # looked up at call time
    with pytest.raises(BenchmarkInterrupted) as caught:
        run(tmp_path)
    assert (caught.value.done, caught.value.total, caught.value.exit_code) == (1, 3, 130)
    document = json.loads((tmp_path / "results.json").read_text())
    assert document["complete"] is False and document["missing"] == ["b.x", "c.x"]
    assert [r["value"] for r in document["results"]] == [1]


def test_without_timing_drops_only_the_wall_clock_fields():
    document = {"wall_s": 3.0, "config": {"started": "x", "seed": 1},
                "results": [{"fit_s": 1.0, "sea": 2.0, "info": {"stages": [{"seconds": 1.0, "status": "ok"}]}}],
                "mean_inference_time_s": 0.4}  # fmt: skip
    assert without_timing(document) == {"config": {"seed": 1}, "results": [{"sea": 2.0, "info": {"stages": [{"status": "ok"}]}}],
                                        "mean_inference_time_s": 0.4}  # fmt: skip


def test_task_ids_must_be_file_names(tmp_path):
    with pytest.raises(ParameterError, match="file-name-safe"):
        Journal(tmp_path, identity(), ["../x"], progress=False)
    with pytest.raises(ParameterError, match="needs the output folder"):
        Journal(None, identity(), TASKS, resume=True, progress=False)
