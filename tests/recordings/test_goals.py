"""Goal alignment: one rule for cdsp.fit / fit_pose / fit_orientation and ``cdsp fit --align-goals``,
and the spread before alignment recorded in the model and shown by ``cdsp info``."""

import numpy as np
import pytest

import cdsp
from cdsp.cli import main
from cdsp.exceptions import DemonstrationError, RecordingError
from cdsp.learn.orientation import fit_orientation
from cdsp.learn.pose import fit_pose
from cdsp.recordings import read_recording, read_recordings
from cdsp.spaces import quaternion as quat

GMR = dict(method="gmr", n_components=2)  # no solver: the goal handling is what is tested


def position_csv(path, offset):
    """A 2-D reach of size 1 (start 1 from its goal) ending at ``offset``."""
    t = np.linspace(0.0, 2.0, 80)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 2.0)
    x = np.column_stack([1.0 - s, 0.3 * np.sin(np.pi * s)]) + np.asarray(offset)
    np.savetxt(path, np.column_stack([t, x]), delimiter=",", header="t,x,y", comments="", fmt="%.17g")
    return path


def pose_csv(path, angle, make_motion):
    """A pose reach whose final orientation is turned by ``angle`` about z (world frame)."""
    t, p, q = make_motion()
    q = quat.multiply(quat.from_rotation_vector([0.0, 0.0, angle]), q)
    np.savetxt(path, np.column_stack([t, p, q]), delimiter=",", header="t,px,py,pz,qw,qx,qy,qz", comments="", fmt="%.17g")
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_python_and_command_line_refuse_the_same_spread(tmp_path, capsys):
    """Goals 0.3 apart on motions of size 1: a spread of 0.15 from the mean goal, above the default
    limit of 10 %. cdsp.fit refuses it as the command line does (the old cdsp.fit aligned any spread
    silently), and both accept it with max_goal_spread."""
    paths = [position_csv(tmp_path / "a.csv", (0.0, 0.0)), position_csv(tmp_path / "b.csv", (0.3, 0.0))]
    demos = [read_recording(p)[0][0] for p in paths]
    with pytest.raises(DemonstrationError) as python:
        cdsp.fit(demos, align_goals=True, **GMR)
    code, _, err = run(capsys, "fit", *paths, "--align-goals", "--method", "gmr", "--components", "2", "-o", tmp_path / "m.json")
    rule = "goal spread 0.15 (15 % of the motion's size 1) is above the alignment limit 0.1 (the default 10 % of the motion's size)"
    assert rule in str(python.value) and "Raise max_goal_spread (cdsp fit --max-goal-spread" in str(python.value)
    assert code == 2 and rule in err and not (tmp_path / "m.json").exists()
    assert cdsp.fit(demos, align_goals=True, max_goal_spread=0.2, **GMR).info["goal_spread"] == pytest.approx(0.15)
    code, _, err = run(capsys, "fit", *paths, "--align-goals", "--max-goal-spread", "0.2", "--method", "gmr",
                       "--components", "2", "-o", tmp_path / "m.json")  # fmt: skip
    assert code == 0, err


def test_the_spread_before_alignment_is_recorded_and_shown(tmp_path, capsys):
    """Aligned goals 0.1 apart: the model records spread 0.05 (5 % of the motion) whether fitted
    from Python or the command line, and ``cdsp info`` shows it (the old command line aligned in the
    reader, so the model recorded nothing)."""
    paths = [position_csv(tmp_path / "a.csv", (0.0, 0.0)), position_csv(tmp_path / "b.csv", (0.1, 0.0))]
    model = tmp_path / "m.json"
    code, out, err = run(capsys, "fit", *paths, "--align-goals", "--method", "gmr", "--components", "2", "-o", model)
    assert code == 0, err
    recorded = cdsp.load(model).info
    assert recorded["aligned_goals"] and recorded["goal_spread"] == pytest.approx(0.05)
    assert recorded["goal_spread_relative"] == pytest.approx(0.05)
    assert "goal spread" in out and "position 0.05 (5 % of the motion's size); aligned onto the mean goal" in out
    code, out, _ = run(capsys, "info", model)
    assert code == 0 and "position 0.05 (5 % of the motion's size); aligned onto the mean goal" in out
    demos = [read_recording(p)[0][0] for p in paths]
    python = cdsp.fit(demos, align_goals=True, **GMR)
    assert python.info["goal_spread"] == recorded["goal_spread"] and python.info["aligned_goals"]
    assert np.allclose(python.goal, cdsp.load(model).goal)  # the same mean goal either way


def test_pose_alignment_records_the_orientation_spread(tmp_path, capsys, make_motion):
    """Final orientations 0.2 rad apart (0.1 from their mean): ``cdsp info`` reports the 0.1 rad that
    was aligned (the old one reported "goal spread 0 rad")."""
    paths = [pose_csv(tmp_path / "a.csv", -0.1, make_motion), pose_csv(tmp_path / "b.csv", 0.1, make_motion)]
    model = tmp_path / "pose.json"
    code, out, err = run(capsys, "fit", *paths, "--kind", "pose", "--align-goals", "--method", "gmr",
                         "--components", "2", "-o", model)  # fmt: skip
    assert code == 0, err
    info = cdsp.load(model).info
    assert info["orientation_goal_spread_rad"] == pytest.approx(0.1, abs=1e-6) and info["position_goal_spread"] == 0.0
    code, out, _ = run(capsys, "info", model)
    assert "goal spread" in out and "orientation 0.1 rad; aligned onto the mean goal" in out


def test_orientation_spread_limit_is_the_same_in_python_and_the_reader(tmp_path, make_motion):
    """Final orientations 0.8 rad apart (0.4 from the mean, above 0.35): fit_orientation, fit_pose
    and the reader refuse them naming max_goal_angle; raised, fit_orientation goes ahead."""
    paths = [pose_csv(tmp_path / "a.csv", -0.4, make_motion), pose_csv(tmp_path / "b.csv", 0.4, make_motion)]
    demos = [read_recording(p)[0][0] for p in paths]
    rule = r"orientation goal spread 0.4 rad is above the alignment limit 0.35 rad .*Raise max_goal_angle"
    with pytest.raises(DemonstrationError, match=rule):
        fit_orientation(demos, align_goals=True, **GMR)
    with pytest.raises(DemonstrationError, match=rule):
        fit_pose(demos, align_goals=True, **GMR)
    with pytest.raises(RecordingError, match=rule):
        read_recordings(paths, align_goals=True)
    model = fit_orientation(demos, align_goals=True, max_goal_angle=0.5, **GMR)
    assert model.info["goal_spread_rad"] == pytest.approx(0.4, abs=1e-6)


def test_limits_apply_with_alignment_only(tmp_path):
    """A limit without alignment would be silently ignored: it is an error instead."""
    from cdsp.exceptions import ParameterError

    demos = [read_recording(position_csv(tmp_path / "a.csv", (0.0, 0.0)))[0][0]]
    with pytest.raises(ParameterError, match="max_goal_spread applies with align_goals=True only"):
        cdsp.fit(demos, max_goal_spread=1.0, **GMR)


def test_the_reader_can_leave_the_alignment_to_the_fit(tmp_path):
    """move_goals=False checks and reports the spread but returns the demonstrations as recorded."""
    paths = [position_csv(tmp_path / "a.csv", (0.0, 0.0)), position_csv(tmp_path / "b.csv", (0.1, 0.0))]
    demos, report = read_recordings(paths, align_goals=True, move_goals=False)
    assert np.allclose(demos[1].goal, [0.1, 0.0]) and "the fit aligns them" in report.goals[-1]


def test_command_line_limits_need_align_goals(tmp_path, capsys):
    """``--max-goal-spread`` without ``--align-goals`` would do nothing: a usage error (exit 2)."""
    path = position_csv(tmp_path / "a.csv", (0.0, 0.0))
    code, _, err = run(capsys, "fit", path, "--max-goal-spread", "1", "-o", tmp_path / "m.json")
    assert code == 2 and "--max-goal-spread and --max-goal-angle apply with --align-goals only" in err


def test_lasa_from_the_command_line_aligns_in_the_fit(tmp_path, capsys):
    """``cdsp fit --lasa Angle --align-goals``: the LASA goals coincide, the model records spread 0."""
    model = tmp_path / "angle.json"
    code, _, err = run(capsys, "fit", "--lasa", "Angle", "--align-goals", "--method", "gmr", "--components", "2", "-o", model)
    assert code == 0, err
    info = cdsp.load(model).info
    assert info["aligned_goals"] and info["goal_spread"] == 0.0
