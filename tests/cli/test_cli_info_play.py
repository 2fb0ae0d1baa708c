"""``cdsp info`` describes a saved model; ``cdsp play`` refuses what it cannot play (an orientation model), in one line."""

import json

import numpy as np
import pytest

from cdsp.cli import main


@pytest.fixture(scope="module")
def position_model(tmp_path_factory):
    """A 2-D model fitted by ``cdsp fit --lasa Angle`` with 2 components."""
    path = tmp_path_factory.mktemp("info") / "angle.json"
    assert main(["fit", "--lasa", "Angle", "--components", "2", "-o", str(path)]) == 0
    return path


def test_info_describes_a_position_model(position_model, capsys):
    """The kind, method, certificate, metric and training data of a position model are printed."""
    capsys.readouterr()
    assert main(["info", str(position_model)]) == 0
    out = capsys.readouterr().out
    for fragment in ("kind", "position", "method", "cdsp", "certificate holds", "metric M",
                     "7 demonstration(s)", "hyper-parameters", "guaranteed rate"):  # fmt: skip
        assert fragment in out, out


def test_info_json(position_model, capsys):
    """``--json`` prints the header fields and the fit's info as JSON."""
    capsys.readouterr()
    assert main(["info", str(position_model), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["kind"] == "position" and document["certified"] is True
    assert document["lmi_max_eig"] < 0 and document["info"]["n_demonstrations"] == 7


def test_info_of_a_missing_model(tmp_path, capsys):
    """A missing model file exits 2 with a one-line message."""
    assert main(["info", str(tmp_path / "none.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such model file" in err[0]


def test_play_refuses_an_orientation_model(capsys, tmp_path):
    """An orientation model alone cannot be played on the arm (2-D and 3-D position models can): exit 2, one line, no HTML."""
    import cdsp
    from cdsp.learn.orientation import fit_orientation
    from tests.conftest import pose_spiral_demonstrations

    model = cdsp.save(fit_orientation(pose_spiral_demonstrations(n_samples=120), n_components=2, refine=False),
                      tmp_path / "turn.json")  # fmt: skip
    capsys.readouterr()
    html = tmp_path / "out.html"
    code = main(["play", str(model), "--robot", "baxter", "--html", str(html)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "plays pose models and 2-D or 3-D position models" in err[0] or "robots package" in err[0]
    assert not html.exists()


def test_fit_pose_csv_files_from_the_command_line(tmp_path, capsys):
    """Three pose CSV files fit as a pose model; the summary names both certificates."""
    from cdsp.spaces import quaternion as quat

    t = np.linspace(0.0, 2.0, 80)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 2.0)
    goal = np.array([0.6, 0.1, 0.35])
    paths = []
    for i, start in enumerate([(0.4, -0.3, 0.2), (0.3, -0.1, 0.3), (0.5, -0.2, 0.1)]):
        p = np.asarray(start) + s[:, None] * (goal - np.asarray(start))
        q = quat.from_rotation_vector((1.0 - s)[:, None] * np.array([0.3 + 0.1 * i, -0.2, 0.4]))
        path = tmp_path / f"demo{i}.csv"
        np.savetxt(path, np.column_stack([t, p, q]), delimiter=",", header="t,px,py,pz,qw,qx,qy,qz", comments="")
        paths.append(str(path))
    out = tmp_path / "pose.json"
    code = main(["fit", *paths, "--kind", "pose", "--components", "2", "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "position lmi_max_eig" in captured.out and "orientation lmi_max_eig" in captured.out
    assert "orientation timing" in captured.out and "time law over" in captured.out
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "goal quaternion" in info and "time law over" in info and "coupled to the reproductions" in info
    untimed = tmp_path / "untimed.json"
    assert main(["fit", *paths, "--kind", "pose", "--components", "2", "--no-timing", "-o", str(untimed)]) == 0
    assert "the field's own speed" in capsys.readouterr().out
    assert main(["fit", *paths, "--kind", "position", "--components", "2", "--no-timing", "-o", str(untimed)]) == 2
    assert "--no-timing applies to orientation and pose" in capsys.readouterr().err


def test_info_describes_a_state_dependent_model(tmp_path, capsys, spiral2d):
    """cdsp info on a cdsp-sd model shows its certified margin and region."""
    import cdsp
    from cdsp.cli import main as cli_main

    model = cdsp.fit(spiral2d, method="cdsp-sd", n_components=3, refine_samples=100, refine_iterations=15,
                     sd_options={"check_per_axis": 60, "pool_points": 2048})  # fmt: skip
    path = cdsp.save(model, tmp_path / "sd.json")
    assert cli_main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "position-sd" in out and "certified margin" in out and "certified region" in out
    assert f"{model.certified_margin:.3e}" in out
