"""``cdsp export MODEL --to c DIR`` and the ``--compiled`` option of ``cdsp play`` and ``cdsp demo``.

Exit codes: 0 exported (or every run converged), 2 bad input on one line without a traceback:
an uncertified or tampered model, no C compiler, a DIR of other files.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import cdsp
from cdsp.cli import main


@pytest.fixture(scope="module")
def saved(spiral2d, tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli_export")
    return {
        "cdsp": cdsp.save(cdsp.fit(spiral2d, n_components=3, refine=False), folder / "spiral.json"),
        "gmr": cdsp.save(cdsp.fit(spiral2d, method="gmr", n_components=3), folder / "spiral_gmr.json"),
    }


def export(capsys, *argv):
    code = main(["export", *[str(arg) for arg in argv]])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_export_writes_builds_and_rolls_out(saved, c_compiler, tmp_path, capsys):
    code, out, err = export(capsys, saved["cdsp"], "--to", "c", tmp_path / "out")
    assert code == 0, out + err
    assert (tmp_path / "out" / "spiral.h").is_file() and (tmp_path / "out" / "libspiral.so").is_file()
    assert "converged=1" in out and "spiral_rollout" in out
    manifest = json.loads((tmp_path / "out" / "cdsp_export.json").read_text())
    assert manifest["name"] == "spiral" and manifest["kind"] == "position"
    code, out, err = export(capsys, saved["cdsp"], tmp_path / "out", "--name", "reach")  # replaces the earlier export
    assert code == 0, err
    assert not (tmp_path / "out" / "spiral.h").exists() and (tmp_path / "out" / "reach.h").is_file()


def test_no_build_needs_no_compiler(saved, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler")
    code, _, err = export(capsys, saved["cdsp"], tmp_path / "sources", "--no-build")
    assert code == 0, err
    assert (tmp_path / "sources" / "Makefile").is_file() and not list((tmp_path / "sources").glob("*.so"))


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("uncertified", "no contraction certificate"),
        ("tampered", "refused"),
        ("no compiler", "was not found on the PATH"),
        ("foreign folder", "not a cdsp export"),
    ],
)
def test_bad_input_exits_2_with_one_line(case, expected, saved, tmp_path, capsys):
    model, target, extra = saved["cdsp"], tmp_path / "out", []
    if case == "uncertified":
        model = saved["gmr"]
    elif case == "tampered":
        document = json.loads(saved["cdsp"].read_text())
        document["model"]["metric"] = [[1.0, 2.0], [2.0, 1.0]]  # not positive definite
        model = tmp_path / "tampered.json"
        model.write_text(json.dumps(document))
    elif case == "no compiler":
        extra = ["--cc", "no-such-compiler"]
    else:
        target.mkdir()
        (target / "keep.txt").write_text("mine")
    code, out, err = export(capsys, model, target, *extra)
    assert code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cdsp export: error:") and expected in lines[0]
    assert "Traceback" not in err
    assert not target.exists() or [p.name for p in target.iterdir()] == ["keep.txt"]


def test_an_uncertified_model_with_allow_uncertified(saved, c_compiler, tmp_path, capsys):
    code, _, err = export(capsys, saved["gmr"], tmp_path / "gmr", "--allow-uncertified")
    assert code == 0, err
    assert "certificate: NONE" in (tmp_path / "gmr" / "spiral_gmr.h").read_text()


def test_export_help_lists_its_options(capsys):
    assert main(["export", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("--to", "--name", "--no-build", "--cc", "--allow-uncertified", "DIR"):
        assert option in out


# --- --compiled on play and demo --------------------------------------------------------------


def _reach_demonstrations():
    """Three 1.5 s reaches in metres in front of Baxter's right gripper (as tests/cli/test_play.py's)."""
    from cdsp import Demonstration

    goal = np.array([0.74, -0.12, -0.06])
    t = np.linspace(0.0, 1.5, 76)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 1.5)
    demos = []
    for i, offset in enumerate([(0.0, -0.1, 0.1), (0.03, -0.12, 0.08), (-0.03, -0.08, 0.12)]):
        start = goal + np.array(offset)
        x = start + s[:, None] * (goal - start) + np.sin(np.pi * s)[:, None] * [0.02, 0.0, 0.0]
        demos.append(Demonstration.from_positions(t, x, goal=goal, label=f"reach[{i}]"))
    return demos


def _run_lines(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.strip().startswith(("playback", "push", "goal_change"))]


def test_play_compiled_gives_the_python_runs(c_compiler, tmp_path, capsys):
    """The compiled field in the control tick: the same three runs and final errors as the Python field."""
    pytest.importorskip("pinocchio")
    model = cdsp.save(cdsp.fit(_reach_demonstrations(), n_components=2, refine=False), tmp_path / "reach.json")
    assert main(["play", str(model), "--duration", "6"]) == 0
    python = capsys.readouterr()
    assert main(["play", str(model), "--duration", "6", "--compiled"]) == 0
    compiled = capsys.readouterr()
    assert "compiled C library" in compiled.out and "compiled the field to C" in compiled.err
    assert _run_lines(compiled.out) == _run_lines(python.out) and len(_run_lines(python.out)) == 3


def test_demo_draw_compiled(c_compiler, tmp_path, capsys):
    pytest.importorskip("pinocchio")
    assert main(["demo", "draw", "--fast", "--no-html", "--compiled", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert ": OK" in out and "field: compiled C" in out


@pytest.mark.slow
def test_demo_pick_and_place_compiled(c_compiler, tmp_path, capsys):
    pytest.importorskip("pinocchio")
    assert main(["demo", "pick_and_place", "--fast", "--no-html", "--compiled", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert ": OK" in out and "field: compiled C (cdsp export, CasADi-generated: twist" in out


@pytest.mark.parametrize("argv", [["play", "model.json", "--compiled"], ["demo", "draw", "--no-html", "--compiled"],
                                  ["demo", "pour", "--no-html", "--compiled"]])  # fmt: skip
def test_compiled_without_a_compiler_exits_2_before_any_work(argv, monkeypatch, capsys):
    pytest.importorskip("pinocchio")
    monkeypatch.setenv("CC", "no-such-compiler")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "no-such-compiler" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


# --- --compiled on rollout ---------------------------------------------------------------------


def test_rollout_compiled_gives_the_python_trajectory(saved, c_compiler, tmp_path, capsys):
    """The same rollout with the field in C: the same steps, the same CSV to rounding."""
    assert main(["rollout", str(saved["cdsp"]), "--start=-3,4", "-o", str(tmp_path / "python.csv")]) == 0
    capsys.readouterr()
    assert main(["rollout", str(saved["cdsp"]), "--start=-3,4", "-o", str(tmp_path / "c.csv"), "--compiled"]) == 0
    captured = capsys.readouterr()
    assert "compiled the field to C" in captured.err and "evaluated by the compiled C library" in captured.out
    python, compiled = (np.loadtxt(tmp_path / name, delimiter=",", skiprows=1) for name in ("python.csv", "c.csv"))
    assert python.shape == compiled.shape and python.shape[0] > 10
    assert np.max(np.abs(python - compiled)) <= 1e-9 * np.max(np.abs(python))


def test_rollout_compiled_refuses_what_cannot_be_compiled(saved, tmp_path, monkeypatch, capsys):
    assert main(["rollout", str(saved["gmr"]), "--start=-3,4", "--compiled"]) == 2  # uncertified: no export
    assert "Traceback" not in capsys.readouterr().err
    monkeypatch.setenv("CC", "no-such-compiler")
    assert main(["rollout", str(saved["cdsp"]), "--start=-3,4", "--compiled", "-o", str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err
    assert "no-such-compiler" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "c.csv").exists()
