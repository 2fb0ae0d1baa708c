"""The compiled control tick (robots.compiled_tick): the Python tick's numbers from one C call.

Its kinematics are Pinocchio's, its QP is DifferentialIK.build's, its step DifferentialIK.step's
(DAQP when a bound is active), to rounding; a playback on it takes the Python tick's joint path
to 1e-9 rad, pushes and goal changes included; it refuses an arm, an IK or a field it was not
compiled for.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots.arm import load_arm
from robots.arms import ARM_DESCRIPTIONS
from robots.compiled_tick import (
    CompiledTick,
    compile_tick,
    kinematics,
    quaternion_of_rotation,
)
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.fields import PointAttractor
from robots.ik import DifferentialIK
from robots.playback import GoalChange, Push, play, reach


def random_configurations(arm, n: int, seed: int) -> np.ndarray:
    """Uniform in the limits, and some with joints at 0 or at a limit (singular postures, active bounds)."""
    rng = np.random.default_rng(seed)
    lower, upper = arm.limits.lower, arm.limits.upper
    q = lower + rng.random((n, arm.n_joints)) * (upper - lower)
    q[::5, rng.integers(arm.n_joints)] = 0.0
    q[1::7] = np.clip(0.0 * q[1::7], lower, upper)  # the zero posture: aligned axes on several arms
    q[2::9, 0] = upper[0] - 1e-4  # next to a limit: its bound is tight
    return q


def relative(found, expected) -> float:
    return float(np.max(np.abs(np.asarray(found) - expected)) / max(float(np.max(np.abs(expected))), 1e-300))


@pytest.mark.parametrize("arm_name", list(ARM_DESCRIPTIONS))
def test_the_symbolic_kinematics_are_pinocchios_on_every_arm(arm_name):
    """Position, quaternion (w >= 0, Eigen's branches) and LOCAL_WORLD_ALIGNED Jacobian, to 1e-14, on Baxter, the Panda, the UR5."""
    description = ARM_DESCRIPTIONS[arm_name]
    arm = load_arm(description.robot, description.side)
    q = ca.SX.sym("q", arm.n_joints)
    position, rotation, jacobian = kinematics(arm, q)
    function = ca.Function("fk", [q], [ca.vertcat(*position), ca.vertcat(*quaternion_of_rotation(rotation)),
                                       ca.vertcat(*[ca.horzcat(*row) for row in jacobian])])  # fmt: skip
    for joints in random_configurations(arm, 200, seed=1):
        p, o, jac = arm.pose_and_jacobian(joints)
        found = [np.array(value) for value in function(joints)]
        assert np.max(np.abs(found[0].ravel() - p)) < 1e-14
        assert np.max(np.abs(found[1].ravel() - o)) < 1e-14
        assert np.max(np.abs(found[2] - jac)) < 1e-14


@pytest.fixture(scope="module")
def pick_and_place(arm, fast_fit, c_compiler):
    demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
    primitive = fit_pose(demos, **fast_fit)
    ik = DifferentialIK(arm, dt=0.01)
    start = reach(arm, demos[0].start_position, demos[0].start_quaternion)
    return primitive, compile_tick(arm, primitive, ik), start.q[-1]


def test_the_compiled_qp_and_step_are_the_ik_s(arm, pick_and_place):
    """At 300 configurations (singular postures and tight bounds among them): the QP, sigma_min, the damping and the step."""
    primitive, tick, _ = pick_and_place
    ik = tick.ik
    active = 0
    for joints in random_configurations(arm, 300, seed=2):
        p, o, jac = arm.pose_and_jacobian(joints)
        twist = np.concatenate(primitive.twist(p, o))
        problem, expected = ik.build(joints, jac, twist), ik.step(joints, twist, jac)
        found_jacobian, found = tick.problem(joints)
        assert relative(found_jacobian, jac) < 1e-13
        for name in ("P", "c", "lower", "upper"):
            assert relative(getattr(found, name), getattr(problem, name)) < 1e-11, name
        assert found.sigma_min == pytest.approx(problem.sigma_min, rel=1e-11, abs=1e-14)
        assert found.damping == pytest.approx(problem.damping, rel=1e-11)
        position, quaternion, found_twist, step = tick.control(joints)
        assert relative(position, p) < 1e-14 and relative(quaternion, o) < 1e-14
        assert relative(found_twist, twist) < 1e-12
        assert relative(step.qdot, expected.qdot) < 1e-9
        assert relative(step.achieved, expected.achieved) < 1e-9
        np.testing.assert_array_equal(step.at_bound, expected.at_bound)
        active += bool(expected.at_bound.any())
    assert active > 10  # the DAQP path was taken too


@pytest.mark.parametrize("timed", [False, True], ids=["untimed", "timed"])
@pytest.mark.parametrize("event", ["push", "goal_change"])
def test_a_playback_on_the_compiled_tick_takes_the_python_ticks_path(arm, pick_and_place, event, timed):
    """Untimed: one C call per tick; timed: the kinematics and the IK in C around the rollout step (the time law) in Python."""
    primitive, tick, start = pick_and_place
    turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.1]), primitive.goal_quaternion)
    events = {"push": [Push(1.5, gripper_displacement=[0.0, 0.06, 0.08])],
              "goal_change": [GoalChange(1.5, position=primitive.goal_position + [-0.03, -0.04, 0.0], quaternion=turned)]}
    python = play(arm, primitive, start, events=events[event], timed=timed)
    compiled = play(arm, tick, start, events=events[event], timed=timed)
    assert python.timed == compiled.timed == timed
    assert compiled.converged and compiled.status == python.status
    assert len(compiled.t) == len(python.t)
    np.testing.assert_allclose(compiled.q, python.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(compiled.position, python.position, rtol=0, atol=1e-9)
    assert compiled.limit_violations(atol=0.0) == []
    np.testing.assert_array_equal(compiled.goal_position[-1], python.goal_position[-1])


def test_the_draw_field_on_a_six_joint_arm(draw_field, c_compiler):
    """The held pen over a 2-D model on a plane (the draw demo's field) on the UR5: the Python tick's path, a goal change included."""
    arm = load_arm("ur5")
    start = reach(arm, draw_field.position_field.to_world(draw_field.position_field.primitive.goal) + [0.03, 0.02, 0.01],
                  draw_field.goal_quaternion)
    assert start.converged, start.message
    tick = compile_tick(arm, draw_field)
    events = [GoalChange(1.0, position=draw_field.goal_position + [0.02, -0.01, 0.0])]
    for timed in (False, True):
        python = play(arm, draw_field, start.q[-1], events=events, duration=4.0, timed=timed)
        compiled = play(arm, tick, start.q[-1], events=events, duration=4.0, timed=timed)
        assert len(compiled.t) == len(python.t) and compiled.status == python.status and compiled.timed == timed
        np.testing.assert_allclose(compiled.q, python.q, rtol=0, atol=1e-9)


def test_a_warped_model_on_the_plane(arm, draw_field, c_compiler):
    """A cdsp-warp model drawn on the plane: the tick writes its field J_phi^-1 f(y) too (the Python twist and step)."""
    from cdsp.data.warp import SLOPE, GaussianWarp
    from cdsp.primitives.warped import WarpedPrimitive
    from robots.fields import HeldOrientation, PlanarField

    plane = draw_field.position_field
    rng = np.random.default_rng(3)
    radii, margins = rng.uniform(0.3, 0.8, 12), rng.uniform(0.2, 0.6, 12)
    directions = rng.normal(size=(12, 2))
    vectors = directions / np.linalg.norm(directions, axis=1, keepdims=True) * ((1 - margins) * radii / SLOPE)[:, None]
    warped = WarpedPrimitive(latent=plane.primitive, warp=GaussianWarp(rng.uniform(-1, 1, (12, 2)), vectors, radii))
    field = HeldOrientation(PlanarField(warped, plane.origin, plane.axes, scale=plane.scale), draw_field.goal_quaternion)
    tick = compile_tick(arm, field.with_goal(position=field.goal_position + [0.01, 0.02, 0.0]))
    moved = tick.field
    for joints in random_configurations(arm, 50, seed=4):
        p, o, jac = arm.pose_and_jacobian(joints)
        twist = np.concatenate(moved.twist(p, o))
        _, _, found, step = tick.control(joints)
        assert relative(found, twist) < 1e-12
        assert relative(step.qdot, tick.ik.step(joints, twist, jac).qdot) < 1e-9


def test_the_tick_is_a_function_of_the_export(pick_and_place):
    """NAME_tick is in the library's header, documented, with its IK's numbers, and the manifest lists it."""
    _, tick, _ = pick_and_place
    library = tick.library
    header = (library.directory / f"{library.name}.h").read_text()
    assert f"int {library.name}_tick(const double *q, const double *goal_x, const double *goal_q, double *position," in header
    assert "Control tick:" in header and "Baxter's right arm" in header and "DAQP" in header
    assert {"tick", "tick_ik", "kinematics"} <= set(library.functions)
    assert library.manifest.entry("tick")["inputs"][0]["size"] == 7
    assert f"int {library.name}_tick_ik(const double *q, const double *jacobian, const double *twist, double *P," in header


def test_a_compiled_tick_refuses_another_arm_ik_or_field(arm, pick_and_place):
    primitive, tick, start = pick_and_place
    with pytest.raises(ParameterError, match="generated for Baxter's right arm"):
        play(load_arm("baxter", "left"), tick, duration=0.1)
    with pytest.raises(ParameterError, match="another IK"):
        play(arm, tick, start, duration=0.1, ik=DifferentialIK(arm, dt=0.01, posture_gain=2.0))
    with pytest.raises(ParameterError, match="pose model"):
        compile_tick(arm, PointAttractor(primitive.goal_position, primitive.goal_quaternion))
    moved = tick.with_goal(position=primitive.goal_position + 0.01)  # a new goal, no new code
    assert isinstance(moved, CompiledTick) and moved.library is tick.library
    np.testing.assert_allclose(moved.twist(*arm.forward_kinematics(start))[0],
                               primitive.with_goal(position=primitive.goal_position + 0.01).twist(*arm.forward_kinematics(start))[0],
                               rtol=1e-12)  # fmt: skip
