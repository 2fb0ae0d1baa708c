"""Output destinations are checked before any work, by one helper, in messages that name the user's path."""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import pytest

import cdsp
import cdsp.bench.lasa
import cdsp.learn
import cdsp.recordings
from cdsp.cli import build_parser, main
from cdsp.cli._common import check_destination
from cdsp.exceptions import UsageError

# Import every command and demo module now: one first imported while `no_work` patches a
# function would keep the patched function after the test.
build_parser()
importlib.import_module("robots.demos.draw")
importlib.import_module("robots.demos.pour")

#: A folder no one may create files in, root included (sysfs), when this system has one.
READ_ONLY = Path("/sys")


def _read_only_folder() -> Path:
    try:
        with open(READ_ONLY / "cdsp-probe", "w"):
            pass
    except OSError:
        return READ_ONLY
    pytest.skip(f"{READ_ONLY} accepts new files here")


def run(capsys, *argv):
    code = main([str(arg) for arg in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert ".tmp" not in lines[0]  # never a temporary file's name
    return lines[0]


@pytest.fixture()
def no_work(monkeypatch):
    """Reading, fitting and benchmarking fail the test if they are reached."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the destination should have been refused before this work")

    monkeypatch.setattr(cdsp.recordings, "read_recordings", forbidden)
    monkeypatch.setattr(cdsp.learn, "fit", forbidden)
    monkeypatch.setattr(cdsp, "fit", forbidden)
    monkeypatch.setattr(cdsp.bench.lasa, "run_lasa_benchmark", forbidden)


@pytest.fixture()
def recording(tmp_path):
    path = tmp_path / "demo.csv"
    path.write_text("t,x,y\n0,1,1\n1,0,0\n")
    return path


# ----------------------------------------------------------------- the helper


def test_a_file_destination_must_be_a_file_in_a_writable_folder(tmp_path):
    """A folder, a missing folder, a file as folder: each refused with the user's path and option."""
    check_destination(tmp_path / "model.json", "-o")  # fine: a new file in an existing folder
    (tmp_path / "model.json").write_text("{}")
    check_destination(tmp_path / "model.json", "-o")  # fine: replaced atomically
    check_destination(Path("model.json"), "-o")  # the current folder
    with pytest.raises(UsageError, match=f"-o {tmp_path}: this is a folder; give a file name, e.g. {tmp_path}/out.csv"):
        check_destination(tmp_path, "-o", example="out.csv")
    missing = tmp_path / "no" / "model.json"
    with pytest.raises(UsageError, match=f"-o {missing}: the folder {missing.parent} does not exist"):
        check_destination(missing, "-o")
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    with pytest.raises(UsageError, match=f"-o {fifo}: not a regular file"):
        check_destination(fifo, "-o")
    below_a_file = tmp_path / "model.json" / "x.json"
    with pytest.raises(UsageError, match="is not a folder"):
        check_destination(below_a_file, "-o")


def test_a_folder_destination_may_be_missing_but_not_a_file(tmp_path):
    """--out DIR: a missing folder (even nested) is created later; a file, or a file above it, is refused."""
    check_destination(tmp_path / "a" / "b", "--out", folder=True)
    assert not (tmp_path / "a").exists()  # the check creates nothing
    (tmp_path / "file").write_text("")
    with pytest.raises(UsageError, match=f"--out {tmp_path / 'file'}: expected a folder"):
        check_destination(tmp_path / "file", "--out", folder=True)
    with pytest.raises(UsageError, match="cannot create the folder"):
        check_destination(tmp_path / "file" / "sub", "--out", folder=True)


def test_a_folder_that_takes_no_new_files_is_refused():
    """Tried by creating a file there (permission bits alone mislead root and read-only mounts)."""
    folder = _read_only_folder()
    with pytest.raises(UsageError, match=f"-o {folder / 'model.json'}: cannot write in the folder {folder}"):
        check_destination(folder / "model.json", "-o")
    with pytest.raises(UsageError, match="cannot write in the folder"):
        check_destination(folder / "results", "--out", folder=True)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs POSIX permissions and a non-root user")
def test_a_read_only_folder_is_refused(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(UsageError, match="cannot write in the folder"):
            check_destination(folder / "model.json", "-o")
    finally:
        folder.chmod(0o700)


# ------------------------------------------------------- each command uses it


def test_fit_into_a_folder_is_refused_before_reading_or_fitting(tmp_path, recording, capsys, no_work):
    """cdsp fit ... -o DIR: exit 2 at once (it failed after the fit, naming a .tmp file)."""
    models = tmp_path / "models"
    models.mkdir()
    code, out, err = run(capsys, "fit", recording, "-o", models)
    assert code == 2 and out == ""
    assert one_line(err) == f"cdsp fit: error: -o {models}: this is a folder; give a file name, e.g. {models}/model.json"
    code, out, err = run(capsys, "fit", "--lasa", "Angle", "-o", models)
    assert code == 2 and "this is a folder" in one_line(err)


def test_fit_into_a_missing_folder_is_refused_before_reading(tmp_path, recording, capsys, no_work):
    target = tmp_path / "missing" / "model.json"
    code, out, err = run(capsys, "fit", recording, "-o", target)
    assert code == 2 and out == ""
    assert f"-o {target}: the folder {target.parent} does not exist" in one_line(err)


def test_fit_into_a_read_only_folder_is_refused(recording, capsys, no_work):
    folder = _read_only_folder()
    code, out, err = run(capsys, "fit", recording, "-o", folder / "model.json")
    assert code == 2 and f"cannot write in the folder {folder}" in one_line(err)


def test_rollout_output_is_checked_before_the_model_is_read(tmp_path, capsys):
    """The -o check comes first: a folder is refused even though the model does not exist either."""
    code, out, err = run(capsys, "rollout", tmp_path / "none.json", "--start", "1,2", "-o", tmp_path)
    assert code == 2 and "-o " + str(tmp_path) + ": this is a folder" in one_line(err)
    code, out, err = run(capsys, "rollout", tmp_path / "none.json", "--start", "1,2", "-o", tmp_path / "x" / "p.csv")
    assert code == 2 and "does not exist" in one_line(err)


def test_bench_out_that_is_a_file_is_refused_before_the_benchmark(tmp_path, capsys, no_work):
    """Every bench suite's --out is a folder; a file there is refused before any task runs."""
    path = tmp_path / "results"
    path.write_text("")
    for suite in (["lasa", "--shapes", "Angle"], ["orientation"], ["robottasks", "--data", tmp_path], ["intent"]):
        code, out, err = run(capsys, "bench", *suite, "--out", path)
        assert code == 2 and f"--out {path}: expected a folder" in one_line(err), suite


def test_demo_out_that_is_a_file_is_refused_before_the_fit(tmp_path, capsys, no_work):
    path = tmp_path / "out"
    path.write_text("")
    code, out, err = run(capsys, "demo", "draw", "--fast", "--out", path)
    assert code == 2 and f"--out {path}: expected a folder" in one_line(err)
    code, out, err = run(capsys, "demo", "pour", "--fast", "--out", path / "sub")
    assert code == 2 and "cannot create the folder" in one_line(err)


def test_the_probe_row_says_what_the_fit_found_and_whether_it_refitted():
    from cdsp.cli._common import _probe_rows

    assert _probe_rows("", None) == [] and _probe_rows("", {}) == []  # a model saved before the probe
    (name, text), = _probe_rows("", {"distance_scaled": 2e-6, "within": 1e-3, "gamma": 1.0})
    assert name == "probe" and "end 2e-06 L" in text and "refitted" not in text
    (_, text), = _probe_rows("", {"distance_scaled": 0.12, "within": 1e-3, "gamma": 1.0, "refit_gamma": 2.0,
                                  "refit_distance_scaled": 4e-5, "kept": "refit"})  # fmt: skip
    assert "end 4e-05 L" in text and "refitted at gamma 2 (the gamma 1 fit ended 0.12 L from it), the refit kept" in text
    (_, text), = _probe_rows("", {"distance_scaled": 0.12, "within": 1e-3, "gamma": 1.0, "refit_gamma": 2.0,
                                  "refit_error": "IPOPT failed", "kept": "first"})  # fmt: skip
    assert "end 0.12 L" in text and "the refit at gamma 2 failed (IPOPT failed), the first fit kept" in text
    (_, text), = _probe_rows("", {"distance_scaled": None, "within": 1e-3, "gamma": 1.0})  # not finite when fitted
    assert "diverged" in text
