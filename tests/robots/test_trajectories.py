"""``--save-trajectory FILE``: each run's joint trajectory (t, q, qdot), closed loop and toppra-retimed, as CSV or npz."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp.cli import main
from cdsp.exceptions import ParameterError
from cdsp.learn.pose import fit_pose
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.playback import Push, play, reach
from robots.retiming import retime_run
from robots.scenarios import RUNS
from robots.trajectories import JointTrajectory, read_trajectories, write_trajectories

NAMES = [f"right_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]


def _runs(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)

    def trajectory(n: int) -> JointTrajectory:
        return JointTrajectory(np.sort(rng.uniform(0, 5, n)), rng.normal(size=(n, 7)), rng.normal(size=(n, 7)) / 3.0)

    return {run: {"closed_loop": trajectory(40 + i), "retimed": trajectory(25 + i)} for i, run in enumerate(RUNS)}


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".CSV"])
def test_a_trajectory_file_reads_back_exactly(tmp_path, suffix):
    runs = _runs()
    path = write_trajectories(tmp_path / f"runs{suffix}", runs, NAMES, arm="right", frame="right_gripper")
    found, names = read_trajectories(path)
    assert names == NAMES and list(found) == list(RUNS)
    for run, kinds in runs.items():
        assert list(found[run]) == ["closed_loop", "retimed"]
        for kind, expected in kinds.items():
            for field in ("t", "q", "qdot"):
                np.testing.assert_array_equal(getattr(found[run][kind], field), getattr(expected, field))  # bit for bit
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary file left


def test_the_csv_layout_has_a_run_and_a_trajectory_column(tmp_path):
    path = write_trajectories(tmp_path / "runs.csv", _runs(), NAMES)
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(["run", "trajectory", "t", *(f"q_{n}" for n in NAMES), *(f"qdot_{n}" for n in NAMES)])
    assert lines[1].startswith("playback,closed_loop,") and lines[-1].startswith("goal_change,retimed,")
    assert len(lines) == 1 + sum(len(t.t) for kinds in _runs().values() for t in kinds.values())


def test_a_bad_suffix_is_refused_and_a_failed_write_keeps_the_file(tmp_path):
    with pytest.raises(ParameterError, match=r"\.csv or \.npz"):
        write_trajectories(tmp_path / "runs.txt", _runs(), NAMES)
    path = write_trajectories(tmp_path / "runs.csv", _runs(), NAMES)
    before = path.read_bytes()
    broken = _runs(1)
    q = broken["push"]["retimed"].q.astype(object)
    q[3, 2] = "not a number"  # fails half-way through the rows
    broken["push"]["retimed"] = JointTrajectory(broken["push"]["retimed"].t, q, broken["push"]["retimed"].qdot)
    with pytest.raises(ValueError):
        write_trajectories(path, broken, NAMES)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["runs.csv"]
    with pytest.raises(ParameterError, match="expected t"):
        write_trajectories(path, {"playback": {"closed_loop": JointTrajectory(np.zeros(3), np.zeros((3, 6)), np.zeros((3, 6)))}},
                           NAMES)  # fmt: skip


def test_a_pushed_run_is_retimed_piece_by_piece(arm, draw_field):
    start = reach(arm, draw_field.position_field.to_world([-30.0, 10.0]), draw_field.goal_quaternion)
    report = play(arm, draw_field, start.q[-1], events=[Push(1.0, gripper_displacement=[0.0, 0.06, 0.08])])
    assert report.converged and report.push_ticks == (100,)
    retimed = retime_run(report)
    assert np.all(np.diff(retimed.t) >= 0) and np.isclose(retimed.t[-1], retimed.duration)
    jump = np.flatnonzero(np.diff(retimed.t) == 0)  # the push: two samples at one time
    assert len(jump) == 1
    np.testing.assert_allclose(retimed.q[jump[0]], report.q[99], atol=1e-9)
    np.testing.assert_allclose(retimed.q[jump[0] + 1], report.q[100], atol=1e-9)
    np.testing.assert_allclose(retimed.q[[0, -1]], report.q[[0, -1]], atol=1e-9)
    assert np.all(np.abs(retimed.qdot) <= arm.limits.velocity * (1 + 1e-9))


@pytest.fixture(scope="module")
def pose_model(tmp_path_factory, fast_fit):
    demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
    return cdsp.save(fit_pose(demos, **fast_fit), tmp_path_factory.mktemp("model") / "pick.json")


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_cdsp_play_saves_the_trajectories(pose_model, tmp_path, capsys, suffix):
    path = tmp_path / f"runs{suffix}"
    code = main(["play", str(pose_model), "--save-trajectory", str(path), "--duration", "12"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert f"trajectories: {path}" in out and "(FK + timed primitive + IK)" in out
    runs, names = read_trajectories(path)
    assert list(runs) == list(RUNS) and names == NAMES
    for kinds in runs.values():
        closed, retimed = kinds["closed_loop"], kinds["retimed"]
        np.testing.assert_allclose(np.diff(closed.t), 0.01, atol=1e-12)
        np.testing.assert_allclose(retimed.q[-1], closed.q[-1], atol=1e-9)  # the same path, retimed
        assert retimed.t[-1] < closed.t[-1]  # toppra's time under the limits is shorter than the closed loop's


def test_a_bad_trajectory_suffix_is_a_usage_error_naming_the_option(pose_model, tmp_path, capsys):
    code = main(["play", str(pose_model), "--save-trajectory", str(tmp_path / "runs.txt")])
    err = capsys.readouterr().err
    assert code == 2 and "--save-trajectory" in err and ".csv or .npz" in err
    assert main(["play", str(pose_model), "--save-trajectory", str(tmp_path / "missing" / "runs.csv")]) == 2
    assert "--save-trajectory" in capsys.readouterr().err
    from robots.demos import draw

    with pytest.raises(SystemExit) as exit_info:
        draw.main(["--save-trajectory", "runs.json", "--no-html"])
    assert exit_info.value.code == 2 and "--save-trajectory" in capsys.readouterr().err


def test_a_demo_saves_the_trajectories(tmp_path, capsys):
    from robots.demos import draw

    path = tmp_path / "draw.npz"
    assert draw.main(["--fast", "--no-html", "--shape", "Angle", "--save-trajectory", str(path)]) == 0
    assert f"trajectories: {path}" in capsys.readouterr().out
    runs, names = read_trajectories(path)
    assert list(runs) == list(RUNS) and len(names) == 7
    with np.load(path) as data:
        assert str(data["arm"]) == "baxter_right" and str(data["frame"]) == "right_gripper"


def test_untimed_field_is_an_explicit_option(pose_model, capsys):
    """cdsp play --untimed-field plays the field without its time law, and the summary says so."""
    assert main(["play", str(pose_model), "--untimed-field", "--duration", "12"]) == 0
    assert "(FK + untimed field + IK)" in capsys.readouterr().out
