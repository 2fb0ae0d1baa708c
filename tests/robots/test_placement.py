"""robots.placement: recordings put into each arm's workspace (units, turn, scale, position), checked, reported."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import cdsp
from cdsp.cli import main
from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots.arm import load_arm
from robots.demos.pose_task import read_demonstrations
from robots.placement import Motion, PlacedField, Placement, guess_units, place
from robots.playback import reach
from robots.synthetic_tasks import TASKS

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robottasks"
RECORDINGS = ("openbox", "pouring", "bottle2shelf")
ARMS = (("baxter", None), ("baxter", "left"), ("panda", None), ("ur5", None))


def shared(name: str) -> Path:
    path = SHARED / f"{name}.npy"
    if not path.is_file():
        pytest.skip(f"{path} is absent: the shared robottasks recordings are not on this machine")
    return path


def test_apply_and_invert_are_inverse():
    """p -> placed -> back, q -> placed -> back; the spec gives the same positions back."""
    rng = np.random.default_rng(0)
    placement = Placement([0.6, -0.2, 0.1], np.radians(40), 0.7, 0.01, [40.0, -50.0, 30.0],
                          quat.from_rotation_vector([0.3, -0.2, 0.5]))  # fmt: skip
    p = rng.normal(size=(5, 3)) * 20
    q = quat.from_rotation_vector(rng.normal(size=(5, 3)))
    assert np.allclose(placement.invert_position(placement.apply_position(p)), p)
    assert np.allclose(np.abs(np.sum(placement.invert_quaternion(placement.apply_quaternion(q)) * q, axis=1)), 1.0)
    assert np.allclose(placement.apply_position(placement.anchor), placement.position)
    # distances scale by units * scale
    d = np.linalg.norm(np.diff(placement.apply_position(p), axis=0), axis=1)
    assert np.allclose(d, 0.007 * np.linalg.norm(np.diff(p, axis=0), axis=1))


def test_units_hint():
    """A span of 850 units on an arm reaching 0.85 m reads as millimetres, with the hint; metres get none."""
    units, name, hint = guess_units(850.0, 0.85)
    assert (units, name) == (0.001, "mm")
    assert "positions span 850 units: millimetres? the arm reaches ~0.85 m" in hint
    assert guess_units(39.4, 0.95)[:2] == (0.01, "cm")
    assert guess_units(0.4, 0.95) == (1.0, "m", None)


@pytest.fixture(scope="module")
def arms():
    return {f"{robot}{'_' + side if side else ''}": load_arm(robot, side) for robot, side in ARMS}


def test_placement_on_the_shared_recordings(arms, capsys):
    """On every arm, each shared recording (cm) gets a placement whose start and goal the playback IK reaches."""
    table = []
    for recording in RECORDINGS:
        demos = read_demonstrations(shared(recording), None, 10.0, align_goals=True)
        motion = Motion.of_demonstrations(demos)
        for name, arm in arms.items():
            task = TASKS["pour"]
            goal_p, goal_q = arm.task_pose(task.positions[-1], task.quaternions[-1])
            report = place(arm, motion, goal_position=goal_p, goal_quaternion=goal_q,
                           extent=0.35 * arm.description.workspace.scale)  # fmt: skip
            assert report.units_hint is not None and "centimetres?" in report.units_hint
            assert report.placement.units == 0.01
            placed = report.placement.apply(demos)
            at_goal = reach(arm, placed[0].goal_position, placed[0].goal_quaternion)
            at_start = reach(arm, placed[0].start_position, placed[0].start_quaternion, at_goal.q[-1])
            table.append((name, recording, report.placement.spec(), report.reachable, at_goal.converged and at_start.converged,
                          report.tried, report.min_margin))  # fmt: skip
            assert report.reachable, f"{name} {recording}: {report}"
            assert at_goal.converged and at_start.converged, f"{name} {recording}: {report}"
    with capsys.disabled():
        print("\narm x recording: --place chosen, reachable (check), reached (playback IK), candidates, margin [rad]")
        for row in table:
            print(f"  {row[0]:13s} {row[1]:13s} {row[2]:36s} {row[3]!s:5s} {row[4]!s:5s} {row[5]:4d} {row[6]:.2f}")


def test_manual_and_none(arms):
    """--place none uses the recordings as they are (cm: out of reach, said so); a manual spec is used as given."""
    demos = read_demonstrations(shared("openbox"), None, 10.0, align_goals=True)
    arm = arms["baxter"]
    none = place(arm, Motion.of_demonstrations(demos), "none")
    assert none.mode == "none" and not none.reachable and "not reachable" in none.reason and none.units_hint
    auto = place(arm, Motion.of_demonstrations(demos))
    manual = place(arm, Motion.of_demonstrations(demos), [float(v) for v in auto.placement.spec().split(",")])
    assert manual.mode == "manual" and manual.reachable
    assert np.allclose(manual.placement.apply_position(demos[0].position), auto.placement.apply_position(demos[0].position), atol=1e-3)


def test_placed_field_maps_twists():
    """PlacedField: v' = k R v, omega' = R omega at the placed pose; its goal is the placed goal."""
    demos = read_demonstrations(shared("openbox"), None, 10.0, align_goals=True)
    model = fit_pose(demos, align_goals=True, n_components=(3,), refine=False)
    placement = Placement([0.6, -0.3, 0.0], np.radians(30), 0.8, 0.01, model.goal_position)
    field = PlacedField(model, placement)
    p, q = demos[0].position[100], demos[0].quaternion[100]
    v, omega = model.twist(p, q)
    v2, omega2 = field.twist(placement.apply_position(p), placement.apply_quaternion(q))
    matrix = quat.to_matrix(placement.rotation)
    assert np.allclose(v2, 0.008 * matrix @ v) and np.allclose(omega2, matrix @ omega)
    assert np.allclose(field.goal_position, [0.6, -0.3, 0.0])


@pytest.mark.parametrize("argv", [["play", "model.json", "--place", "1,2"], ["play", "model.json", "--place", "x,y,z,0,1"],
                                  ["demo", "pour", "--place", "upstairs"], ["demo", "pour", "--place", "0,0,0,0,-1"]])  # fmt: skip
def test_a_bad_place_exits_2_in_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--place" in err[0] and "expected auto, none, or x,y,z,yaw,scale" in err[0]


def test_play_a_model_fitted_in_centimetres(tmp_path, capsys):
    """cdsp play openbox.json (fitted on the cm recording) plays: placed (cm hint), every run converged; --place none explains."""
    demos = read_demonstrations(shared("openbox"), None, 10.0, align_goals=True)
    model = cdsp.save(fit_pose(demos, align_goals=True, n_components=(3,), refine=False), tmp_path / "openbox.json")
    code = main(["play", str(model), "--event-time", "3"])
    captured = capsys.readouterr()
    assert code == 0, captured.out + captured.err
    assert "placement (auto)" in captured.err and "centimetres?" in captured.err and ": OK" in captured.out
    code = main(["play", str(model), "--place", "none"])
    captured = capsys.readouterr()
    assert code == 2
    assert "placement (none)" in captured.err and "not reachable" in captured.err and "centimetres?" in captured.err


@pytest.mark.slow
@pytest.mark.parametrize("recording", RECORDINGS)
@pytest.mark.parametrize("demo", ["pour", "pick_and_place", "insert_wire"])
@pytest.mark.parametrize("robot", ["baxter", "baxter --arm left", "panda", "ur5"])
def test_every_pose_demo_on_every_shared_recording(robot, demo, recording, capsys):
    """The matrix arm x demo x shared recording: placed (auto), every run within 5 mm and 0.02 rad, limits kept, exit 0."""
    code = main(["demo", demo, "--robot", *robot.split(), "--fast", "--no-html", "--data", str(shared(recording))])
    captured = capsys.readouterr()
    assert code == 0, captured.out + captured.err
    out = captured.out
    assert "placement (auto)" in out and ": OK" in out, out
    for run in ("playback", "push", "goal_change"):
        line = next(line for line in out.splitlines() if line.strip().startswith(run))
        millimetres, radians = (float(v) for v in re.search(r"final error\s+([\d.]+) mm\s+([\d.]+) rad", line).groups())
        assert "converged" in line and "limits kept" in line, line
        assert millimetres < 5.0 and radians < 0.02, line
