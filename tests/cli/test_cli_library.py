"""``cdsp library fit``, ``cdsp library info`` and ``cdsp tune``: exit codes, tables, errors on one line, Ctrl-C and --resume."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cdsp.cli import main
from cdsp.datasets.lasa import load_lasa

KEEP = np.r_[0:999:4, 999]  # every 4th sample and the last: short, fast fits


def run(capsys, *argv):
    code = main([str(arg) for arg in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Two skills as a user has them: an .npy stack (t, x, y) and a folder of CSV files."""
    folder = tmp_path_factory.mktemp("recordings")
    angle = [np.column_stack([d.t[KEEP], d.x[KEEP]]) for d in load_lasa("Angle")[:3]]
    np.save(folder / "reach.npy", np.stack(angle))
    (folder / "wipe").mkdir()
    for i, demo in enumerate(load_lasa("Sine")[:3]):
        np.savetxt(folder / "wipe" / f"demo{i}.csv", np.column_stack([demo.t[KEEP], demo.x[KEEP]]), delimiter=",",
                   header="t,x,y", comments="")  # fmt: skip
    return folder


def test_library_fit_and_info_on_recordings(recordings, tmp_path, capsys):
    lib = tmp_path / "lib"
    code, out, err = run(capsys, "library", "fit", recordings / "reach.npy", recordings / "wipe", "--components", "3",
                         "--out", lib, "--jobs", "1", "-q")  # fmt: skip
    assert code == 0, err
    assert "library " in out and "2 of 2 skill(s) fitted" in out
    index = json.loads((lib / "index.json").read_text())
    assert sorted(index["skills"]) == ["reach", "wipe"] and (lib / "reach.json").is_file()
    code, out, err = run(capsys, "library", "info", lib)
    assert code == 0, err
    assert "reach " in out and "wipe " in out and "2 loaded with their certificates, 0 refused" in out
    lines = [line for line in out.splitlines() if line.startswith("reach ")]
    assert "cdsp" in lines[0] and "yes" in lines[0] and lines[0].rstrip().endswith("ok")


def test_info_refuses_an_edited_model_and_exits_2(recordings, tmp_path, capsys):
    lib = tmp_path / "lib"
    assert run(capsys, "library", "fit", recordings / "reach.npy", "--components", "3", "--out", lib, "--jobs", "1",
               "-q")[0] == 0  # fmt: skip
    model = json.loads((lib / "reach.json").read_text())
    model["model"]["goal"] = [1.0, 1.0]
    (lib / "reach.json").write_text(json.dumps(model))
    code, out, err = run(capsys, "library", "info", lib)
    assert code == 2 and "changed since the library index was written" in err and "1 refused" in out


@pytest.mark.parametrize(("argv", "message"), [
    (["library", "fit", "--out", "{tmp}/lib"], "expected RECORDING files or folders, or --lasa NAMES"),
    (["library", "fit", "--lasa", "Nope", "--out", "{tmp}/lib"], "Nope"),
    (["library", "fit", "--lasa", "Angle", "--out", "{tmp}/other"], "not a cdsp skill library"),
    (["library", "fit", "{tmp}/missing.npy", "--out", "{tmp}/lib"], "no such file or folder"),
    (["library", "info", "{tmp}/nowhere"], "is not a cdsp skill library"),
    (["tune", "--lasa", "Angle", "--out", "{tmp}/lib", "--methods", "gmr,nope"], "nope"),
    (["tune", "--lasa", "Angle", "--out", "{tmp}/lib", "--components", "0"], "positive integers"),
    (["tune", "--lasa", "Angle", "--out", "{tmp}/lib", "--executor", "threads"], "expected an executor"),
])  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "mine.txt").write_text("not a library")
    code, out, err = run(capsys, *[a.format(tmp=tmp_path) for a in argv])
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "lib").exists() and [p.name for p in (tmp_path / "other").iterdir()] == ["mine.txt"]


def test_tune_prints_the_table_of_candidates_and_saves_the_chosen_model(recordings, tmp_path, capsys):
    lib = tmp_path / "lib"
    argv = ["tune", recordings / "reach.npy", "--components", "2,3", "--gammas", "1", "--out", lib, "--jobs", "1", "-q"]
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    assert "reach: held-out dtwd over 3 folds" in out and "<- chosen" in out and "cdsp K=2 gamma=1" in out
    entry = json.loads((lib / "index.json").read_text())["skills"]["reach"]
    assert entry["tuning"]["chosen"] in out and (lib / "tuning" / "results.json").is_file()
    code, out, err = run(capsys, *argv[:-1], "--resume")  # every fold and the refit are reused (said without -q)
    assert code == 0 and "6 of 6 task(s) reused" in err and "1 of 1 skill(s) already fitted" in err, err
    code, out, err = run(capsys, "library", "info", lib)
    assert "reach: tuned by leave-one-out dtwd over 3 folds, 2 candidates" in out


def test_ctrl_c_keeps_the_finished_skills_and_resume_completes_the_library(tmp_path, capsys):
    lib = tmp_path / "lib"
    names = "Angle,BendedLine,CShape,DoubleBendedLine,GShape,heee,JShape,Khamesh,Leaf_1,Leaf_2"
    command = [sys.executable, "-m", "cdsp.cli", "library", "fit", "--lasa", names, "--out", str(lib), "--jobs", "2", "-q"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = time.perf_counter()
    while not ((lib / "index.json").is_file() and json.loads((lib / "index.json").read_text())["skills"]):
        assert process.poll() is None and time.perf_counter() - started < 240, "no skill finished"
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "interrupted by SIGINT" in stderr and "--resume" in stderr and "Traceback" not in stderr
    kept = json.loads((lib / "index.json").read_text())["skills"]
    assert 1 <= len(kept) < 10 and all(entry["status"] == "ok" for entry in kept.values())
    code, out, err = run(capsys, "library", "fit", "--lasa", names, "--out", lib, "--jobs", "2", "--resume")
    assert code == 0 and f"{len(kept)} of 10 skill(s) already fitted" in err, err
    assert len(json.loads((lib / "index.json").read_text())["skills"]) == 10


def test_a_skill_that_fails_is_listed_and_the_command_exits_1(recordings, tmp_path, capsys):
    bad = tmp_path / "bad.npy"
    demos = np.load(recordings / "reach.npy")
    demos[1, :, 1:] += np.linspace(0.0, 30.0, demos.shape[1])[:, None]  # ends 30 mm away from the others
    np.save(bad, demos)
    code, out, err = run(capsys, "library", "fit", bad, recordings / "wipe", "--components", "3", "--out",
                         tmp_path / "lib", "--jobs", "1", "-q")  # fmt: skip
    assert code == 1, err
    assert "1 of 2 skill(s) fitted; failed: bad" in out and "FAILED: RecordingError" in out
    assert "skill bad" in err and "end at different goals" in err
    assert json.loads((tmp_path / "lib" / "index.json").read_text())["skills"]["wipe"]["status"] == "ok"


def test_the_table_of_candidates_shows_failed_folds_as_the_index_stores_them():
    """A candidate with a failed fold has mean inf, which the index stores as null: the table still prints it."""
    from cdsp.cli.tune import candidate_lines

    rows = [{"rank": 2, "label": "cdsp K=6 gamma=1", "mean": None, "scores": [None, 3.0], "failed_folds": 1,
             "unconverged_folds": 0, "errors": ["FitError: no"]},
            {"rank": 1, "label": "cdsp K=8 gamma=1", "mean": 2.5, "scores": [2.0, 3.0], "failed_folds": 0,
             "unconverged_folds": 1, "errors": []}]  # fmt: skip
    lines = candidate_lines(rows).splitlines()
    assert "<- chosen" in lines[1] and "1 not converged" in lines[1]
    assert " inf " in lines[2] and "fail 3" in lines[2] and "1 failed (FitError: no)" in lines[2]
