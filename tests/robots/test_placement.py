"""robots.placement: recordings and models put into each arm's workspace (units, turn, scale, position), checked on the
learned primitive's reproductions, reported; position models placed too. The matrix arm x demo x data: test_robot_demos.py."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

import cdsp
from cdsp import Demonstration
from cdsp.cli import main
from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots.arm import load_arm
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.fields import HeldOrientation, PlanarField
from robots.placement import (
    PLANE_AXES,
    Motion,
    PlacedField,
    Placement,
    PosePath,
    guess_units,
    place,
)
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


# --- the learned primitive's reproductions ---------------------------------------------------------


def _detour(motion: Motion, reach_out: float) -> np.ndarray:
    """The motion's path swung ``reach_out`` metres along +x in the middle: a reproduction that is not the demonstration."""
    bump = np.sin(np.linspace(0.0, np.pi, len(motion.positions)))[:, None] * np.array([reach_out, 0.0, 0.0])
    return motion.positions + bump


@pytest.fixture(scope="module")
def shipped_motion():
    return Motion.of_demonstrations(read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0))


def test_a_reproduction_out_of_reach_is_re_placed(arms, shipped_motion):
    """The demonstrated path is reachable where the learned reproduction is not: the search goes on and says so."""
    m = shipped_motion
    reproduction = PosePath("learned reproduction", _detour(m, 1.5), m.quaternions)
    report = place(arms["baxter"], dataclasses.replace(m, reproductions=(reproduction,)), extent=0.35)
    assert report.reachable, report
    learned = sum(n for why, n in report.rejected.items() if why.startswith("learned reproduction"))
    assert learned > 0 and f"(re-placed: {learned} candidates reached the demonstrated path but not the learned" in report.reason
    assert "and the learned primitive's reproduction from the demonstration's start reachable" in report.reason
    plain = place(arms["baxter"], m, extent=0.35)  # without it: the first candidate
    assert plain.tried == 1 and report.tried > 1
    assert report.placement.spec() != plain.placement.spec()


def test_a_reproduction_never_reachable_is_explained(arms, shipped_motion):
    """Played: the candidate is refused with the reason; from another demonstration's start (not played): kept, with a note."""
    m = shipped_motion
    arm = arms["baxter"]
    spec = [float(v) for v in place(arm, m, extent=0.35).placement.spec().split(",")]
    far = PosePath("learned reproduction", _detour(m, 3.0), m.quaternions)
    refused = place(arm, dataclasses.replace(m, reproductions=(far,)), spec)
    assert not refused.reachable and refused.mode == "manual"
    assert re.search(r"not reachable: learned reproduction (leaves the reachable workspace|needs a jump)", refused.reason), refused
    other = dataclasses.replace(far, kind="learned reproduction from another demonstration's start", played=False)
    kept = place(arm, dataclasses.replace(m, reproductions=(other,)), spec)
    assert kept.reachable and len(kept.notes) == 1 and "learned reproduction from another demonstration's start" in kept.notes[0]
    assert "(not played)" in kept.notes[0] and "note: " in str(kept)


def test_no_placement_is_one_line_with_the_reasons(monkeypatch, capsys):
    """When no candidate's learned reproduction is reachable, the demo stops: exit 2, the report, one error line naming why."""
    import robots.placement

    def never(self, paths, x_start=None, *, goal=True):
        return "learned reproduction leaves the reachable workspace (or runs into a joint limit)", None, []

    monkeypatch.setattr(robots.placement, "YAWS", (0, 90))
    monkeypatch.setattr(robots.placement._Checker, "quick", never)
    code = main(["demo", "pour", "--fast", "--no-html", "--data", str(shared("pouring"))])
    captured = capsys.readouterr()
    assert code == 2, captured.out + captured.err
    assert "why: no candidate passed (84 tried: 3 scales x 2 orientations x 7 goal positions x 2 turns)" in captured.out
    (line,) = captured.err.strip().splitlines()
    assert line.startswith("error: the demonstrations cannot be placed in the workspace of Baxter's right arm: no candidate passed")
    assert "(84 learned reproduction leaves the reachable workspace (or runs into a joint limit)); try a smaller --extent" in line
    assert "Traceback" not in captured.err


def test_pick_and_place_openbox_on_baxters_left_arm(capsys):
    """Issue 18's failing case (it stalled 287-302 mm from the goal): re-placed by the reproductions, every run converges."""
    code = main(["demo", "pick_and_place", "--fast", "--no-html", "--robot", "baxter", "--arm", "left",
                 "--data", str(shared("openbox"))])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.out + captured.err
    assert "re-placed:" in captured.out and "learned primitive's reproductions from the 9 demonstrations' starts" in captured.out
    _converged(captured.out)


def test_the_event_runs_are_checked(tmp_path, capsys):
    """A goal change out of every reach: the placement checks the run, keeps the first candidate and says that run may stall."""
    from tests.cli.test_play import reach_demonstrations

    model = cdsp.save(cdsp.fit(reach_demonstrations(), n_components=2), tmp_path / "reach.json")
    code = main(["play", str(model), "--goal-shift", "2,0,0", "--duration", "4"])
    captured = capsys.readouterr()
    assert code == 1, captured.out + captured.err
    assert "note: the push or goal-change run leaves the reach for each candidate checked with them" in captured.err
    assert "goal-change run's learned reproduction" in captured.err and "--place 0.74,-0.12,-0.06,0,1" in captured.err


# --- position models ----------------------------------------------------------------------------------


def test_the_plane_is_the_draw_demos_table():
    from robots.demos.draw import TABLE_AXES

    assert PLANE_AXES == TABLE_AXES


def test_a_placed_planar_field_is_the_planar_field_in_the_arm(sshape_demos, fast_fit):
    """PlacedField(HeldOrientation(PlanarField(model, 0, PLANE_AXES, 1))) = PlanarField(model, t - k R A u*, R A, k)."""
    model = cdsp.fit(sshape_demos, **fast_fit)
    axes = np.array(PLANE_AXES)
    held = quat.from_rotation_vector([0.0, 3.0, 0.0])
    placement = Placement([0.6, -0.3, -0.1], np.radians(30), 0.5, 0.01, np.zeros(3), quat.from_rotation_vector([0.0, 0.0, -0.5]))
    placed = PlacedField(HeldOrientation(PlanarField(model, np.zeros(3), axes, scale=1.0), held), placement)
    rotated = quat.to_matrix(placement.rotation) @ axes
    direct = PlanarField(model, placement.position, rotated, scale=placement.factor)
    for u in sshape_demos[0].x[::200]:
        p = direct.to_world(u) + [0.0, 0.0, 0.01]  # a little off the plane
        v, omega = placed.twist(p, placement.apply_quaternion(held))
        np.testing.assert_allclose(v, direct.velocity(p), atol=1e-12)
        np.testing.assert_allclose(omega, 0.0, atol=1e-9)  # the held orientation, placed
    np.testing.assert_allclose(placed.goal_position, placement.position)


def _trajectory_positions(arm, runs: Path, run: str = "playback") -> np.ndarray:
    with np.load(runs) as data:
        q = data[f"{run}/closed_loop/q"]
    return np.array([arm.forward_kinematics(x)[0] for x in q])


def test_play_a_2d_model_on_the_table(arms, tmp_path, capsys):
    """cdsp play of a 2-D LASA model: placed on the table (the draw demo's), --extent across, pen down; every run converges."""
    model = tmp_path / "angle.json"
    assert main(["fit", "--lasa", "Angle", "--components", "2", "-o", str(model)]) == 0
    capsys.readouterr()
    runs = tmp_path / "runs.npz"
    code = main(["play", str(model), "--save-trajectory", str(runs)])
    captured = capsys.readouterr()
    assert code == 0, captured.out + captured.err
    assert "placement (auto)" in captured.err and "scaled to the --extent 0.2 m" in captured.err and ": OK" in captured.out
    assert "the learned primitive's reproduction and its push and goal-change runs reachable" in captured.err
    _converged(captured.out)
    arm = arms["baxter"]
    drawn = _trajectory_positions(arm, runs)
    assert np.ptp(drawn[:, 2]) < 2e-3  # on the horizontal table
    assert 0.12 < np.max(np.ptp(drawn[:, :2], axis=0)) < 0.2 * np.sqrt(2)  # --extent 0.2 m across (turned about the vertical)
    code = main(["play", str(model), "--place", "0.68,-0.28,-0.1,0,0.002", "--robot", "panda"])
    captured = capsys.readouterr()
    assert code in (0, 1) and "placement (manual)" in captured.err and "[--place 0.68,-0.28,-0.1,0,0.002]" in captured.err


def test_play_a_3d_model_in_millimetres(tmp_path, capsys):
    """A 3-D position model fitted in millimetres: placed (units guessed, hinted), every run converges; --place none explains, exit 2."""
    from tests.cli.test_play import reach_demonstrations

    demos = [Demonstration.from_positions(d.t, 1e3 * d.x, goal=1e3 * d.goal, label=d.label) for d in reach_demonstrations()]
    model = cdsp.save(cdsp.fit(demos, n_components=2), tmp_path / "reach_mm.json")
    code = main(["play", str(model), "--robot", "ur5"])
    captured = capsys.readouterr()
    assert code == 0, captured.out + captured.err
    assert "placement (auto)" in captured.err and "  units: positions span" in captured.err and "units m (x1)" not in captured.err
    _converged(captured.out)
    code = main(["play", str(model), "--place", "none"])
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2 and "cannot reach the model as it is" in lines[-1] and "positions span" in lines[-1]
    assert "Traceback" not in captured.err


def _converged(out: str) -> None:
    assert ": OK" in out, out
    for run in ("playback", "push", "goal_change"):
        line = next(line for line in out.splitlines() if line.strip().startswith(run))
        millimetres, radians = (float(v) for v in re.search(r"final error\s+([\d.]+) mm\s+([\d.]+) rad", line).groups())
        assert "converged" in line and "limits kept" in line, line
        assert millimetres < 5.0 and radians < 0.02, line
