"""Skill libraries: one model per skill, an index that describes each, failures kept apart, nothing lost."""

import json

import numpy as np
import pytest

from cdsp import Demonstration
from cdsp.exceptions import LibraryError, ParameterError, RecordingError
from cdsp.io import load
from cdsp.skills import (
    Skill,
    fit_library,
    lasa_skills,
    load_skill,
    read_library,
    recording_skills,
)

FAST = {"n_components": 3}  # one K candidate: a fit of a short LASA skill takes well under a second


def short(name, n_demos=3):
    """A LASA motion with its first demonstrations, every 4th sample (fast fits)."""
    skill = lasa_skills(name)[0]
    keep = np.r_[0:999:4, 999]  # the last sample too: every demonstration ends at the goal
    demos = tuple(Demonstration.from_positions(d.t[keep], d.x[keep]) for d in skill.demos[:n_demos])
    return Skill(name, "position", demos, skill.source)


def broken(name="Broken"):
    """Two demonstrations that end 50 mm apart: the fit refuses them (no align_goals)."""
    t = np.linspace(0.0, 1.0, 50)
    a = np.stack([1 - t, 1 - t], axis=1) * 100
    return Skill(name, "position", (Demonstration.from_positions(t, a), Demonstration.from_positions(t, a + [50.0, 0.0] * (t[:, None] ** 2))), "made up")


def test_every_skill_gets_a_checked_model_and_an_index_entry(tmp_path):
    document = fit_library([short("Angle"), short("Sine")], tmp_path / "lib", options=FAST, jobs=1, progress=False)
    assert document == read_library(tmp_path / "lib")
    assert list(document["skills"]) == ["Angle", "Sine"]
    for name, entry in document["skills"].items():
        assert entry["status"] == "ok" and entry["kind"] == "position" and entry["method"] == "cdsp"
        assert entry["certificate"]["certified"] and entry["certificate"]["margin"] < 0
        assert entry["fitted"] == {"n_components": 3, "gamma": 1.0}
        assert entry["fit_error"]["vrmse"] > 0 and entry["reproduction_error"]["dtwd"] > 0
        assert entry["converged"] == (entry["final_max"]["position"] <= 0.1) and entry["final_max"]["position"] < 5
        assert entry["fit_s"] > 0 and entry["n_demos"] == 3
        model = load(tmp_path / "lib" / entry["model_file"])
        assert model.n_components == 3
        assert load_skill(tmp_path / "lib", name).to_dict() == model.to_dict()


def test_a_failed_skill_is_listed_with_its_error_and_the_others_are_kept(tmp_path):
    document = fit_library([broken(), short("Angle")], tmp_path / "lib", options=FAST, jobs=1, progress=False)
    failed = document["skills"]["Broken"]
    assert failed["status"] == "failed" and "goal" in failed["error"] and "model_file" not in failed
    assert document["skills"]["Angle"]["status"] == "ok"
    assert sorted(p.name for p in (tmp_path / "lib").iterdir()) == ["Angle.json", "index.json"]


def test_a_refit_that_fails_keeps_the_earlier_model_and_notes_the_attempt(tmp_path):
    folder = tmp_path / "lib"
    fit_library([short("Angle")], folder, options=FAST, jobs=1, progress=False)
    before = (folder / "Angle.json").read_bytes()
    document = fit_library([broken("Angle")], folder, options=FAST, jobs=1, progress=False)
    entry = document["skills"]["Angle"]
    assert entry["status"] == "ok" and "goal" in entry["last_attempt"]["error"]
    assert (folder / "Angle.json").read_bytes() == before


def test_an_existing_library_is_added_to(tmp_path):
    folder = tmp_path / "lib"
    fit_library([short("Angle")], folder, options=FAST, jobs=1, progress=False)
    document = fit_library([short("Sine")], folder, options=FAST, jobs=1, progress=False)
    assert sorted(document["skills"]) == ["Angle", "Sine"]


def test_an_edited_model_file_is_refused_by_name(tmp_path):
    folder = tmp_path / "lib"
    fit_library([short("Angle")], folder, options=FAST, jobs=1, progress=False)
    path = folder / "Angle.json"
    data = json.loads(path.read_text())
    data["model"]["gamma"] = 50.0
    path.write_text(json.dumps(data))
    with pytest.raises(LibraryError, match="changed since the library index was written"):
        load_skill(folder, "Angle")
    with pytest.raises(LibraryError, match="no skill named 'Nope'"):
        load_skill(folder, "Nope")


def test_folders_that_are_not_libraries_are_refused_before_any_fit(tmp_path):
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(LibraryError, match="not a cdsp skill library"):
        fit_library([short("Angle")], tmp_path / "other", jobs=1, progress=False)
    assert [p.name for p in (tmp_path / "other").iterdir()] == ["notes.txt"]
    with pytest.raises(LibraryError, match="no such folder"):
        read_library(tmp_path / "missing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "index.json").write_text('{"format": "something else"}')
    with pytest.raises(LibraryError, match="not a cdsp library index"):
        read_library(tmp_path / "bad")


def test_skills_need_unique_file_names():
    with pytest.raises(ParameterError, match="two skills are named 'Angle'"):
        fit_library([short("Angle"), short("Angle")], "unused", jobs=1, progress=False)
    with pytest.raises(ParameterError, match="skill name"):
        Skill("../escape", "position", short("Angle").demos, "x")


def test_an_interrupted_library_keeps_the_skills_that_finished(tmp_path, monkeypatch):
    from cdsp.bench import runner
    from cdsp.bench.runner import BenchmarkInterrupted

    real = runner.run_tasks

    def stop_after_first(function, tasks, **kwargs):
        on_result = kwargs.pop("on_result")

        def first_then_stop(index, result):
            on_result(index, result)
            raise BenchmarkInterrupted(2)

        return real(function, tasks, on_result=first_then_stop, **kwargs)

    monkeypatch.setattr(runner, "run_tasks", stop_after_first)
    with pytest.raises(BenchmarkInterrupted):
        fit_library([short("Angle"), short("Sine")], tmp_path / "lib", options=FAST, jobs=1, progress=False)
    assert list(read_library(tmp_path / "lib")["skills"]) == ["Angle"]
    assert load_skill(tmp_path / "lib", "Angle").n_components == 3


def test_recordings_become_skills_named_after_their_file_or_folder(tmp_path):
    stack = np.stack([np.column_stack([d.t, d.x]) for d in short("Angle").demos])
    np.save(tmp_path / "angle.npy", stack)
    (tmp_path / "sine").mkdir()
    for i, demo in enumerate(short("Sine").demos):
        np.savetxt(tmp_path / "sine" / f"demo{i}.csv", np.column_stack([demo.t, demo.x]), delimiter=",",
                   header="t,x,y", comments="")  # fmt: skip
    skills = recording_skills([tmp_path / "angle.npy", tmp_path / "sine"])
    assert [(s.name, s.kind, len(s.demos)) for s in skills] == [("angle", "position", 3), ("sine", "position", 3)]
    with pytest.raises(RecordingError, match="no such file or folder"):
        recording_skills([tmp_path / "missing"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="holds no recording"):
        recording_skills([tmp_path / "empty"])
