"""Every arm of robots.arms (Baxter's two arms, Franka Panda, UR5): it loads, its frame, limits, IK and playback.

The frame names, joint counts and limits below were read from example-robot-data 6.0.0's URDFs
with Pinocchio; a test fails if the installed package or robots/arms.py disagrees.
"""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
import umsgpack

import cdsp
from cdsp import Demonstration
from cdsp.cli import main
from cdsp.exceptions import ParameterError
from cdsp.spaces import quaternion as quat
from robots.arm import Arm, load_arm
from robots.arms import (
    ARM_DESCRIPTIONS,
    REFERENCE_DOWN,
    REFERENCE_ORIGIN,
    ROBOT_NAMES,
    description_of,
)
from robots.baxter import BaxterArm
from robots.demos.draw import TABLE_CENTER, pen_quaternion, table
from robots.fields import HeldOrientation, PlanarField
from robots.playback import Push, play, reach

NAMES = tuple(ARM_DESCRIPTIONS)

#: (joints, controlled frame, first joint, last joint) of each arm, from the URDFs.
EXPECTED = {
    "baxter_right": (7, "right_gripper", "right_s0", "right_w2"),
    "baxter_left": (7, "left_gripper", "left_s0", "left_w2"),
    "panda": (7, "panda_hand_tcp", "panda_joint1", "panda_joint7"),
    "ur5": (6, "tool0", "shoulder_pan_joint", "wrist_3_joint"),
}


@pytest.fixture(scope="module")
def arms() -> dict[str, Arm]:
    return {name: load_arm(ARM_DESCRIPTIONS[name].robot, ARM_DESCRIPTIONS[name].side) for name in NAMES}


def _commands(html: str) -> list[dict]:
    """The meshcat commands a standalone HTML file replays (as tests/robots/test_viewer.py decodes them)."""
    blobs = re.findall(r'^"([A-Za-z0-9+/=]+)",?$', html, flags=re.MULTILINE)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _limits_kept_every_tick(report) -> None:
    limits = report.limits
    assert np.all(report.q >= limits.lower - 1e-12) and np.all(report.q <= limits.upper + 1e-12)
    assert np.all(np.abs(report.qdot) <= limits.velocity + 1e-12)
    assert report.limit_violations(atol=0.0) == []


def test_the_robot_names_and_their_arms():
    """--robot baxter|panda|ur5; Baxter has two arms; an unknown name lists the choices on one line."""
    assert ROBOT_NAMES == ("baxter", "panda", "ur5")
    assert description_of("baxter").name == "baxter_right" and description_of("baxter", "left").name == "baxter_left"
    assert description_of("panda").name == "panda" and description_of("ur5").name == "ur5"
    with pytest.raises(ParameterError, match=r"^unknown robot 'kuka'; choose one of: baxter, panda, ur5$"):
        description_of("kuka")
    with pytest.raises(ParameterError, match="the panda has one arm"):
        load_arm("panda", "left")
    with pytest.raises(ParameterError, match="unknown arm 'nope'; valid arms: baxter_right, baxter_left, panda, ur5"):
        Arm("nope")


@pytest.mark.parametrize("name", NAMES)
def test_each_arm_loads_with_its_frame_joints_and_limits(arms, name):
    """The reduced model has the arm's joints (the rest locked), the frame rides on the last joint, limits are the URDF's."""
    arm = arms[name]
    n, frame, first, last = EXPECTED[name]
    assert isinstance(arm, Arm) and arm.name == name and arm.n_joints == n == arm.model.nq
    assert arm.joint_names[0] == first and arm.joint_names[-1] == last
    assert arm.frame_name == frame and frame in arm.arm_frames()
    assert arm.model.frames[arm.model.getFrameId(frame)].parentJoint == arm.model.njoints - 1
    full = arm.full_model
    for j, joint in enumerate(arm.joint_names):  # position and velocity limits straight from the URDF
        k = full.joints[full.getJointId(joint)]
        assert arm.limits.lower[j] == full.lowerPositionLimit[k.idx_q] and arm.limits.upper[j] == full.upperPositionLimit[k.idx_q]
        assert arm.limits.velocity[j] == full.velocityLimit[k.idx_v]
    description = arm.description
    np.testing.assert_array_equal(arm.limits.acceleration, description.acceleration)  # the URDFs have none
    assert np.all(arm.limits.acceleration > 0) and description.acceleration_source and description.neutral_source
    assert arm.limits.violations(arm.neutral) == []
    assert arm.full_configuration(arm.neutral).shape == (full.nq,)


def test_the_documented_frames_and_limits():
    """Panda's TCP is 0.1034 m beyond panda_hand along its z; UR5's joints turn +-2 pi (elbow +-pi); Franka's documented accelerations."""
    panda = Arm("panda")
    hand = Arm("panda", frame="panda_hand")
    p_tcp, q_tcp = panda.forward_kinematics(panda.neutral)
    p_hand, q_hand = hand.forward_kinematics(panda.neutral)
    np.testing.assert_allclose(p_tcp - p_hand, 0.1034 * quat.to_matrix(q_hand)[:, 2], atol=1e-9)
    np.testing.assert_allclose(panda.limits.acceleration, [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
    np.testing.assert_allclose(panda.limits.velocity, [2.175] * 4 + [2.61] * 3)
    ur5 = Arm("ur5")
    two_pi = [2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi]  # the hardware's +-360 degrees, the elbow +-180
    np.testing.assert_allclose(ur5.limits.upper, two_pi)
    np.testing.assert_allclose(ur5.limits.lower, -np.array(two_pi))
    assert ur5.urdf.name == "ur5_robot.urdf"
    with pytest.raises(ParameterError, match=r"unknown frame 'hand' for the Franka Panda; end-effector frames: panda_hand_tcp, "):
        Arm("panda", frame="hand")


@pytest.mark.parametrize("name", NAMES)
def test_jacobian_matches_finite_differences(arms, name):
    """The LOCAL_WORLD_ALIGNED Jacobian's rows [v; omega] match finite differences of the FK on every arm."""
    arm = arms[name]
    q = arm.neutral + 0.1
    p0, q0, jacobian = arm.pose_and_jacobian(q)
    assert jacobian.shape == (6, arm.n_joints)
    h = 1e-6
    for j in range(arm.n_joints):
        dq = np.zeros(arm.n_joints)
        dq[j] = h
        p1, q1 = arm.forward_kinematics(q + dq)
        np.testing.assert_allclose((p1 - p0) / h, jacobian[:3, j], atol=1e-5)
        np.testing.assert_allclose(quat.angular_velocity(q0, q1, h), jacobian[3:, j], atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_ik_reaches_a_nearby_pose_within_the_limits(arms, name):
    """From the neutral posture to a pose 12 cm and 0.3 rad away: converged, every limit kept at every tick."""
    arm = arms[name]
    position, quaternion = arm.forward_kinematics(arm.neutral)
    target = position + [0.05, -0.08, -0.07]
    turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.3]), quaternion)
    report = reach(arm, target, turned)
    assert report.converged, report.message
    assert np.linalg.norm(report.position[-1] - target) < 1e-3 and report.final_orientation_error < 5e-3
    _limits_kept_every_tick(report)
    assert report.arm == name and report.q.shape[1] == arm.n_joints


@pytest.mark.parametrize("name", NAMES)
def test_an_unreachable_pose_stalls_within_the_limits(arms, name):
    """A goal 2 m away: the run ends as unreachable or singular, never beyond a limit, and says which arm."""
    arm = arms[name]
    position, quaternion = arm.forward_kinematics(arm.neutral)
    report = reach(arm, position + [2.0, 0.0, 0.0], quaternion, duration=15.0)
    assert report.status in ("unreachable", "singular"), report.message
    _limits_kept_every_tick(report)
    assert arm.title[1:] in report.message


@pytest.mark.parametrize("name", NAMES)
def test_the_task_workspace(arms, name):
    """task_pose: the reference origin goes to the arm's origin, world-frame turns are kept, the tool points down."""
    arm = arms[name]
    origin, _ = arm.task_pose(REFERENCE_ORIGIN)
    np.testing.assert_allclose(origin, arm.description.workspace.origin)
    down = arm.down_quaternion
    np.testing.assert_allclose(quat.to_matrix(down)[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    turn = quat.from_rotation_vector([0.7, 0.0, 0.2])
    a, b = np.asarray(REFERENCE_DOWN), quat.multiply(turn, REFERENCE_DOWN)
    _, (qa, qb) = arm.task_pose(np.zeros((2, 3)), np.stack([a, b]))
    assert quat.distance(quat.multiply(qb, quat.conjugate(qa)), turn) < 1e-9  # the same turn, on this arm's tool
    assert quat.distance(qa, down) < 1e-7  # "tool down" goes to this arm's tool down
    start = reach(arm, *arm.task_pose(TABLE_CENTER, REFERENCE_DOWN))  # the draw demo's table centre is within reach
    assert start.converged, start.message


def test_baxter_right_is_the_reference():
    """The reference tasks are Baxter's right arm's: task_pose is the identity there, bit for bit."""
    right = BaxterArm("right")
    np.testing.assert_allclose(right.down_quaternion, REFERENCE_DOWN, atol=1e-7)
    np.testing.assert_array_equal(right.tool_change, quat.IDENTITY)
    p = np.array([[0.6, -0.4, 0.1]])
    q = quat.from_rotation_vector([[0.1, 0.2, 0.3]])
    p2, q2 = right.task_pose(p, q)
    np.testing.assert_array_equal(p2, p)
    np.testing.assert_array_equal(q2, q)


@pytest.mark.parametrize("name", NAMES)
def test_a_short_playback_converges_on_each_arm(arms, name, sshape_demos, fast_fit):
    """The draw field on the arm's table, with a 10 cm push: converged within 5 mm and 0.02 rad, limits kept at every tick."""
    arm = arms[name]
    primitive = _sshape(sshape_demos, fast_fit)
    points = np.concatenate([d.x for d in sshape_demos])
    low, high = points.min(axis=0), points.max(axis=0)
    center, axes = table(arm)
    scale = 0.2 / float(np.max(high - low))
    plane = PlanarField(primitive, center - scale * axes @ ((low + high) / 2.0), axes, scale=scale)
    field = HeldOrientation(plane, pen_quaternion(arm))
    start = reach(arm, plane.to_world(sshape_demos[0].start), field.goal_quaternion)
    assert start.converged, start.message
    report = play(arm, field, start.q[-1], events=[Push(1.5, gripper_displacement=[0.0, 0.06, 0.08])])
    assert report.converged, report.message
    assert report.final_position_error < 5e-3 and report.final_orientation_error < 0.02
    _limits_kept_every_tick(report)
    assert np.linalg.norm(report.position[150] - report.position[149]) > 0.09  # the push moved the tool


_FITTED: dict = {}


def _sshape(demos, fast_fit):
    if "sshape" not in _FITTED:
        _FITTED["sshape"] = cdsp.fit(demos, **fast_fit)
    return _FITTED["sshape"]


@pytest.mark.parametrize("name", NAMES)
def test_the_scene_draws_each_arm(arms, name):
    """The HTML scene holds the arm's own meshes, animates its moving links only, and its title names the robot."""
    from robots.viewer import PlaybackScene

    arm = arms[name]
    position, quaternion = arm.forward_kinematics(arm.neutral)
    report = reach(arm, position + [0.05, -0.05, -0.05], quaternion)
    scene = PlaybackScene(arm, max_faces=300)
    scene.animate([report])
    html = scene.html()
    robot = arm.robot
    link = {"baxter_right": "right_wrist", "baxter_left": "left_wrist", "panda": "panda_link7", "ur5": "wrist_3_link"}[name]
    still = {"baxter_right": "torso", "baxter_left": "torso", "panda": "panda_link0", "ur5": "base_link"}[name]
    commands = _commands(html)
    objects = [c["path"] for c in commands if c["type"] == "set_object"]
    assert any(p.startswith(f"/meshcat/{robot}/{link}") for p in objects), objects
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    clips = [clip["path"] for clip in animation["animations"]]
    assert any(link in p for p in clips) and not any(still in p for p in clips)
    assert re.search(r"<title>cdsp: [^<]*" + {"baxter": "Baxter", "panda": "Franka Panda", "ur5": "UR5"}[robot], html)


# --- the command line -------------------------------------------------------------------------------

#: Goal of a reach in metres that Baxter's right arm, the Panda and the UR5 can all play.
GOALS = {"panda": np.array([0.45, 0.05, 0.22]), "ur5": np.array([0.45, 0.10, 0.22])}


def _reach_model(goal, path):
    """Three 1.5 s reaches ending at ``goal``, the first from cdsp play's default start (goal + (0, -0.1, 0.1))."""
    t = np.linspace(0.0, 1.5, 76)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 1.5)
    demos = []
    for i, offset in enumerate([(0.0, -0.1, 0.1), (0.03, -0.12, 0.08), (-0.03, -0.08, 0.12)]):
        start = goal + np.array(offset)
        x = start + s[:, None] * (goal - start) + np.sin(np.pi * s)[:, None] * [0.02, 0.0, 0.0]
        demos.append(Demonstration.from_positions(t, x, goal=goal, label=f"reach[{i}]"))
    return cdsp.save(cdsp.fit(demos, n_components=2), path)


@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_cdsp_play_on_another_robot(robot, tmp_path, capsys):
    """cdsp play MODEL --robot panda|ur5: three converged runs within the limits, exit 0; the trajectories name the arm."""
    model = _reach_model(GOALS[robot], tmp_path / "reach.json")
    runs = tmp_path / "runs.npz"
    code = main(["play", str(model), "--robot", robot, "--save-trajectory", str(runs)])
    out, err = capsys.readouterr()
    assert code == 0, out + err
    assert ": OK" in out and out.count("converged") == 3 and "limits kept" in out
    assert ARM_DESCRIPTIONS[robot].title in err  # "playing ... on the Franka Panda (panda_hand_tcp)"
    with np.load(runs) as data:
        assert str(data["arm"]) == robot and data["playback/closed_loop/q"].shape[1] == EXPECTED[robot][0]


def test_cdsp_demo_draw_on_the_ur5(tmp_path, capsys):
    """cdsp demo draw --robot ur5: three converged runs within 5 mm and 0.02 rad, limits kept, the UR5 drawn."""
    code = main(["demo", "draw", "--robot", "ur5", "--fast", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, out + err
    _check_demo_summary(out)
    assert "draw Sshape (the UR5, 0.20 m): OK" in out
    (html,) = tmp_path.glob("*.html")
    objects = [c["path"] for c in _commands(html.read_text()) if c["type"] == "set_object"]
    assert any(p.startswith("/meshcat/ur5/wrist_3_link") for p in objects)


def _check_demo_summary(out: str) -> None:
    assert ": OK" in out, out
    for run in ("playback", "push", "goal_change"):
        line = next(line for line in out.splitlines() if line.strip().startswith(run))
        millimetres, radians = (float(v) for v in re.search(r"final error\s+([\d.]+) mm\s+([\d.]+) rad", line).groups())
        assert "converged" in line and "limits kept" in line, line
        assert millimetres < 5.0 and radians < 0.02, line
    assert "push, gripper moved 0.1" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "draw", "--robot", "kuka"], "--robot 'kuka': unknown robot; choose one of: baxter, panda, ur5"),
        (["demo", "pour", "--robot", "panda", "--arm", "left"], "--arm left: the panda has one arm (--arm is for baxter)"),
        (["play", "MODEL", "--robot", "kuka"], "--robot 'kuka': unknown robot; choose one of: baxter, panda, ur5"),
    ],
)  # fmt: skip
def test_an_unknown_robot_is_one_line_listing_the_choices(argv, message, tmp_path, capsys):
    """Exit 2 and one line on stderr naming the choices, before any work (nothing written, no model read)."""
    argv = [str(tmp_path / "missing.json") if a == "MODEL" else a for a in argv] + (["--out", str(tmp_path / "o")] if argv[0] == "demo" else [])
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], captured.err
    assert captured.out == "" and not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.parametrize("demo", ["draw", "pour", "pick_and_place", "insert_wire"])
@pytest.mark.parametrize("robot", ["baxter", "baxter --arm left", "panda", "ur5"])
def test_every_demo_converges_on_every_arm(demo, robot, tmp_path, capsys):
    """The matrix arm x demo, shipped data: every run within 5 mm and 0.02 rad, limits kept, exit 0."""
    code = main(["demo", demo, "--robot", *robot.split(), "--fast", "--no-html"])
    out, err = capsys.readouterr()
    assert code == 0, out + err
    _check_demo_summary(out)
