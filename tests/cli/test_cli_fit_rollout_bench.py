"""The ``cdsp`` command line: fit, rollout and bench, and one-line errors with exit code 2."""

import json
import subprocess
import sys

import numpy as np
import pytest

from cdsp.cli import main, read_demonstration_file
from cdsp.datasets.lasa import load_lasa
from cdsp.exceptions import DemonstrationError
from cdsp.io import load


def run(capsys, *argv):
    """Run the command line in-process; return (exit code, stdout, stderr)."""
    code = main([str(arg) for arg in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(err, *fragments):
    """stderr holds exactly one line, no traceback, with every fragment in it."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """A model fitted by ``cdsp fit --lasa Angle`` with 2 components."""
    path = tmp_path_factory.mktemp("cli") / "angle.json"
    assert main(["fit", "--lasa", "Angle", "--components", "2", "-o", str(path)]) == 0
    return path


def write_demo_files(folder, suffix, n=3, step=10, offset=(0.0, 0.0)):
    """Write n LASA Sine demonstrations (every step-th sample) as files; return the paths."""
    paths = []
    for i, demo in enumerate(load_lasa("Sine")[:n]):
        keep = np.unique(np.r_[0 : demo.n_samples : step, demo.n_samples - 1])  # keep the goal
        shift = np.array(offset) if i else 0.0
        table = np.column_stack([demo.t[keep], demo.x[keep] + shift])
        path = folder / f"demo{i}{suffix}"
        if suffix == ".csv":
            np.savetxt(path, table, delimiter=",", header="t,x1,x2", comments="")
        elif suffix == ".npy":
            np.save(path, table)
        else:
            np.savez(path, t=table[:, 0], x=table[:, 1:])
        paths.append(path)
    return paths


# --------------------------------------------------------------------- fit


def test_fit_lasa_saves_a_model_and_prints_a_summary(model_file, capsys, tmp_path):
    """``cdsp fit --lasa`` writes a loadable model and reports method, K, time, certificate."""
    model = load(model_file)
    assert model.n_components == 2
    assert model.method == "cdsp"
    code, out, err = run(capsys, "fit", "--lasa", "angle", "--components", "2",
                         "-o", tmp_path / "m.json")  # fmt: skip
    assert code == 0
    for field in ("method", "components", "fit time", "solver", "lmi_max_eig"):
        assert field in out
    assert "certificate holds" in out
    assert "fitting cdsp" in err


@pytest.mark.parametrize("suffix", [".csv", ".npy", ".npz"])
def test_fit_from_demonstration_files(capsys, tmp_path, suffix):
    """Demonstrations given as .csv, .npy or .npz files of columns t, x1, x2 can be fitted."""
    paths = write_demo_files(tmp_path, suffix)
    code, out, err = run(capsys, "fit", *paths, "--method", "gmr", "--components", "2",
                         "-o", tmp_path / "m.json")  # fmt: skip
    assert code == 0, err
    assert load(tmp_path / "m.json").method == "gmr"
    assert "n/a" in out  # gmr has no certificate


def test_read_demonstration_file_computes_velocities(tmp_path):
    """A demonstration file becomes a Demonstration with velocities from its positions."""
    (path,) = write_demo_files(tmp_path, ".csv", n=1, step=1)
    demo = read_demonstration_file(path)
    source = load_lasa("Sine")[0]
    assert np.array_equal(demo.x, source.x)
    assert demo.label == "demo0.csv"
    assert np.allclose(demo.xdot[:-1], np.gradient(source.x, source.t, axis=0)[:-1])


def test_read_demonstration_file_of_the_wrong_shape(tmp_path):
    """An array that is not (n, 3) or (n, 4) says what was expected and what came."""
    path = tmp_path / "bad.npy"
    np.save(path, np.zeros((10, 6)))
    with pytest.raises(DemonstrationError, match=r"expected an array of shape \(n, 3\) or "
                       r"\(n, 4\) \(columns t, x1..xd\), got \(10, 6\)"):  # fmt: skip
        read_demonstration_file(path)


def test_fit_goal_mismatch_needs_align_goals(capsys, tmp_path):
    """Demonstrations ending at different goals are refused unless --align-goals is given."""
    paths = write_demo_files(tmp_path, ".npy", offset=(5.0, -3.0))
    code, _, err = run(capsys, "fit", *paths, "-o", tmp_path / "m.json")
    assert code == 2
    assert_one_line_error(err, "cdsp fit: error:", "different goals", "align")
    code, _, err = run(capsys, "fit", *paths, "--align-goals", "--method", "gmr",
                       "--components", "1", "-o", tmp_path / "m.json")  # fmt: skip
    assert code == 0, err


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["--lasa", "Circle"], ["unknown LASA motion 'Circle'", "Angle"]),
        (["missing.csv"], ["missing.csv: no such demonstration file"]),
        ([], ["expected demonstration files or --lasa SHAPE, got neither"]),
        (["demo.txt"], ["expected a .csv, .npy or .npz demonstration file, got '.txt'"]),
    ],
)
def test_fit_user_errors_are_one_line(capsys, tmp_path, monkeypatch, argv, fragments):
    """Bad fit inputs exit with code 2 and a one-line message on stderr."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demo.txt").write_text("0,1,2\n")
    code, out, err = run(capsys, "fit", *argv, "-o", "m.json")
    assert code == 2
    assert_one_line_error(err, *fragments)
    assert not (tmp_path / "m.json").exists()


# --------------------------------------------------------------------- rollout


def test_rollout_until_converged_writes_a_csv(model_file, capsys, tmp_path):
    """``cdsp rollout`` from a negative start converges and writes t, x1, x2 columns."""
    out_csv = tmp_path / "path.csv"
    code, out, err = run(capsys, "rollout", model_file, "--start", "-180,10", "-o", out_csv)
    assert code == 0, err
    assert "converged       yes" in out
    assert "final distance" in out
    lines = out_csv.read_text().splitlines()
    assert lines[0] == "t,x1,x2"
    table = np.loadtxt(out_csv, delimiter=",", skiprows=1)
    assert np.array_equal(table[0, 1:], [-180.0, 10.0])
    assert np.linalg.norm(table[-1, 1:]) <= 0.1 + 1e-9


def test_rollout_fixed_steps(model_file, capsys, tmp_path):
    """``--steps N`` gives N steps, N + 1 samples, at the given dt."""
    out_csv = tmp_path / "path.csv"
    code, out, _ = run(capsys, "rollout", model_file, "--start=-100,5", "--steps", "20",
                       "--dt", "0.01", "-o", out_csv)  # fmt: skip
    assert code == 0
    assert "20 of dt 0.01 s" in out
    table = np.loadtxt(out_csv, delimiter=",", skiprows=1)
    assert table.shape == (21, 3)
    assert np.allclose(np.diff(table[:, 0]), 0.01)


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["--start", "1,2,3"], ["cdsp rollout: error:", "expected 2 coordinates", "got 3"]),
    ],
)
def test_rollout_wrong_start_dimension(model_file, capsys, argv, fragments):
    """A start of the wrong dimension exits 2 with a one-line message."""
    code, _, err = run(capsys, "rollout", model_file, *argv)
    assert code == 2
    assert_one_line_error(err, *fragments)


def test_rollout_of_a_missing_or_corrupt_model(capsys, tmp_path):
    """A missing or corrupt model file exits 2 with a one-line message naming the file."""
    code, _, err = run(capsys, "rollout", tmp_path / "none.json", "--start", "1,2")
    assert code == 2
    assert_one_line_error(err, "none.json", "no such model file")
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text('{"format": "cdsp-primitive", "vers')
    code, _, err = run(capsys, "rollout", corrupt, "--start", "1,2")
    assert code == 2
    assert_one_line_error(err, "corrupt.json", "invalid JSON")


# --------------------------------------------------------------------- usage


@pytest.mark.parametrize(
    "argv",
    [
        ["frobnicate"],
        [],
        ["fit", "--lasa", "Angle"],  # no -o
        ["fit", "--lasa", "Angle", "-o", "m.json", "--components", "0"],
        ["fit", "--lasa", "Angle", "-o", "m.json", "--components", "4,x"],
        ["fit", "--lasa", "Angle", "-o", "m.json", "--method", "lpvds"],
        ["rollout", "m.json", "--start", "a,b"],
        ["rollout", "m.json", "--start", "1,2", "--steps", "3", "--until-converged"],
        ["bench", "lasa", "--methods", "cdsp,dmp"],
        ["bench", "lasa", "--jobs", "0"],
        ["bench", "chess"],
    ],
)
def test_usage_errors_exit_2(capsys, argv):
    """Malformed command lines exit with code 2 and argparse's usage message, no traceback."""
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert "error:" in err
    assert "Traceback" not in err


def test_help_exits_0_and_documents_demo_files(capsys):
    """``cdsp fit --help`` exits 0 and describes the demonstration file format."""
    code, out, _ = run(capsys, "fit", "--help")
    assert code == 0
    assert "columns 1..d are the positions" in " ".join(out.split())


def test_console_error_has_no_traceback(tmp_path):
    """Run as a process, a user error prints one line on stderr and exits with code 2."""
    result = subprocess.run(
        [sys.executable, "-m", "cdsp.cli", "rollout", str(tmp_path / "x.json"), "--start", "1,2"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert result.returncode == 2
    assert_one_line_error(result.stderr, "no such model file")


# --------------------------------------------------------------------- bench


def test_bench_lasa_writes_results_and_figures(capsys, tmp_path):
    """``cdsp bench lasa`` on one motion writes results.json with the fields and the figures."""
    out_dir = tmp_path / "bench"
    code, out, err = run(capsys, "bench", "lasa", "--shapes", "Line", "--methods", "cdsp,gmr",
                         "--components", "2", "--jobs", "1", "--out", out_dir)  # fmt: skip
    assert code == 0, err
    document = json.loads((out_dir / "results.json").read_text())
    assert document["protocol"] == "all"
    assert [(r["shape"], r["method"]) for r in document["results"]] == [
        ("Line", "cdsp"), ("Line", "gmr")
    ]  # fmt: skip
    for record in document["results"]:
        for field in ("sea", "vrmse", "dtwd", "final_dist_max", "converged", "fit_s",
                      "lmi_max_eig", "n_components", "solver_status"):  # fmt: skip
            assert field in record
    assert document["results"][0]["lmi_max_eig"] < 0
    assert document["results"][1]["lmi_max_eig"] is None
    for method in ("cdsp", "gmr"):
        summary = document["summary"][method]
        for field in ("sea", "vrmse", "dtwd", "final_dist_max", "median_fit_s", "max_fit_s",
                      "converged_all", "n_converged", "n_motions"):  # fmt: skip
            assert field in summary
        assert (out_dir / f"grid_{method}.png").stat().st_size > 0
    assert (out_dir / "metrics.png").stat().st_size > 0
    assert "mean SEA" in out and "cdsp" in out and "/1" in out
    assert "Line" in err  # the per-task progress line


def test_bench_unknown_shape(capsys, tmp_path):
    """An unknown LASA motion exits 2 with a one-line message listing the valid ones."""
    code, _, err = run(capsys, "bench", "lasa", "--shapes", "Angle,Circle", "--out", tmp_path)
    assert code == 2
    assert_one_line_error(err, "unknown LASA motion 'Circle'", "Sshape")


def test_rollout_of_a_pose_model_is_a_clear_usage_error(tmp_path, capsys):
    """cdsp rollout runs position models; an orientation model gets a one-line error, not a traceback."""
    import cdsp

    path = tmp_path / "hold.json"
    cdsp.save(cdsp.hold_orientation([1.0, 0.0, 0.0, 0.0]), path)
    assert main(["rollout", str(path), "--start", "1,2,3"]) == 2
    err = capsys.readouterr().err
    assert "position models" in err and "Traceback" not in err


def test_fit_cdsp_sd_reports_its_region(tmp_path, capsys):
    """cdsp fit --method cdsp-sd prints the pointwise certificate and the certified region."""
    out_path = tmp_path / "angle_sd.json"
    assert main(["fit", "--lasa", "Angle", "--method", "cdsp-sd", "--components", "3", "-o", str(out_path)]) == 0
    out = capsys.readouterr().out
    assert "position-sd, d = 2" in out and "certified margin" in out and "certified region" in out
    assert out_path.is_file()


def test_fit_passes_warp_and_sd_options_to_the_fit(tmp_path, capsys, monkeypatch):
    """--warp-option / --sd-option NAME=VALUE reach cdsp.fit as dicts, values read as JSON (else words)."""
    import cdsp.learn
    from cdsp.exceptions import ParameterError

    seen = {}

    def no_fit(demos, n_components=None, **options):  # the command reads its default K from the signature
        seen.update(options)
        raise ParameterError("stopped by the test")

    monkeypatch.setattr(cdsp.learn, "fit", no_fit)
    code, _, err = run(capsys, "fit", "--lasa", "Angle", "--method", "cdsp-warp", "--warp-option", "refit_rate=2",
                       "--warp-option", "search=pursuit", "--warp-option", "betas=[0.5, 1]", "-o", tmp_path / "m.json")  # fmt: skip
    assert code == 2 and "stopped by the test" in err and not (tmp_path / "m.json").exists()
    assert seen["warp_options"] == {"refit_rate": 2, "search": "pursuit", "betas": [0.5, 1]}
    seen.clear()
    run(capsys, "fit", "--lasa", "Angle", "--method", "cdsp-sd", "--sd-option", "region_margin=0.5", "-o", tmp_path / "m.json")
    assert seen["sd_options"] == {"region_margin": 0.5} and "warp_options" not in seen


@pytest.mark.parametrize(("argv", "fragments"), [
    (["--method", "cdsp-warp", "--warp-option", "refit_rate=0.5"], ["warp option refit_rate must be a finite number >= 1"]),
    (["--method", "cdsp-warp", "--warp-option", "bogus=1"], ["unknown warp option(s) ['bogus']"]),
    (["--method", "cdsp", "--warp-option", "refit_rate=2"], ["warp_options apply to method 'cdsp-warp' only"]),
    (["--method", "cdsp-warp", "--warp-option", "refit"], ["--warp-option: expected NAME=VALUE"]),
])  # fmt: skip
def test_bad_warp_options_on_the_command_line_are_refused_before_fitting(capsys, tmp_path, argv, fragments):
    code, _, err = run(capsys, "fit", "--lasa", "Angle", *argv, "-o", tmp_path / "m.json")
    assert code == 2 and "Traceback" not in err and not (tmp_path / "m.json").exists()
    assert all(fragment in err for fragment in fragments), err


@pytest.mark.parametrize(("text", "expected"), [
    ("refit_rate=2", ("refit_rate", 2)), ("margin=1e-3", ("margin", 1e-3)), ("steps=1e2", ("steps", 100)),
    ("keep_plain=True", ("keep_plain", True)), ("keep_plain=false", ("keep_plain", False)),
    ("betas=[0.5, 1]", ("betas", [0.5, 1])), ("search=pursuit", ("search", "pursuit")),
    (" target = lines ", ("target", "lines")), ("target=a=b", ("target", "a=b")),
])  # fmt: skip
def test_method_option_values_are_read_as_json_or_words(text, expected):
    from cdsp.cli.fit import _option

    assert _option(text) == expected


@pytest.mark.parametrize("text", ["refit", "=2", "refit_rate=", "  =  "])
def test_a_method_option_needs_a_name_and_a_value(text):
    import argparse

    from cdsp.cli.fit import _option

    with pytest.raises(argparse.ArgumentTypeError, match="expected NAME=VALUE"):
        _option(text)
