"""Tests of cdsp.primitives.pose: position and orientation primitives on one clock, fitted, rolled out and saved."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest

import cdsp
from cdsp.data.pose_demonstration import PoseDemonstration, mean_quaternion
from cdsp.exceptions import DemonstrationError, ModelFileError, ParameterError
from cdsp.learn.pose import fit_pose
from cdsp.primitives.pose import PosePrimitive, PoseRollout
from cdsp.spaces import quaternion as quat

#: Convergence tolerances: position [m] for the synthetic spirals, orientation [rad].
POSITION_TOL = 1e-4
ANGLE_TOL = 1e-3

#: The real recordings (../shared/data relative to the project root, where developer and CI machines
#: have them; the data set: docs/benchmarks.md#recorded-poses-robottasks).
ROBOTTASKS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robottasks"
ROBOTTASKS_CLOCK_S = 10.0  # no timestamps are stored: a uniform 10 s clock per demonstration
ROBOTTASKS_POSITION_TOL = 0.1  # [cm]


@pytest.fixture(scope="module")
def pose_primitive(pose_demos):
    """A pose primitive fitted on the synthetic spirals (K = 3 for both parts, about 0.5 s)."""
    return fit_pose(pose_demos, n_components=3)


def random_poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return rng.uniform(-1.0, 1.0, size=(n, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)


def assert_unit(q: np.ndarray) -> None:
    assert np.max(np.abs(np.linalg.norm(q, axis=-1) - 1.0)) < 1e-12


def load_robottasks(task: str) -> list[PoseDemonstration]:
    path = ROBOTTASKS / f"{task}.npy"
    if not path.is_file():
        pytest.skip(f"real recordings not found at {path} (the shared data folder is absent on this machine)")
    data = np.load(path)
    assert data.shape == (9, 1000, 7), data.shape  # px, py, pz [cm], qw, qx, qy, qz
    t = np.linspace(0.0, ROBOTTASKS_CLOCK_S, data.shape[1])
    return [PoseDemonstration(t, d[:, :3], d[:, 3:], label=f"{task}[{i}]") for i, d in enumerate(data)]


# --- the field -------------------------------------------------------------------------


def test_twist_shapes_and_values(pose_primitive, pose_demos):
    """twist() gives (v (3,), omega (3,)): the position field and the orientation field, zero at the goal."""
    demo = pose_demos[0]
    v, omega = pose_primitive.twist(demo.position[10], demo.quaternion[10])
    assert v.shape == (3,) and omega.shape == (3,)
    np.testing.assert_array_equal(v, pose_primitive.position.velocity(demo.position[10]))
    np.testing.assert_array_equal(omega, pose_primitive.orientation.angular_velocity(demo.quaternion[10]))
    assert np.linalg.norm(v) > 0.01 and np.linalg.norm(omega) > 0.1
    v0, omega0 = pose_primitive.twist(pose_primitive.goal_position, pose_primitive.goal_quaternion)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(omega0, 0.0, atol=1e-12)


def test_parts_and_certificate(pose_primitive, pose_demos):
    """Both parts are certified; the pose certificate is the worse of the two; goals are the demonstrations'."""
    assert pose_primitive.certified and pose_primitive.method == "cdsp"
    worst = max(pose_primitive.position.certified_margin, pose_primitive.orientation.certified_margin)
    assert pose_primitive.certified_margin == worst < 0
    np.testing.assert_allclose(pose_primitive.goal_position, pose_demos[0].goal_position)
    assert quat.distance(pose_primitive.goal_quaternion, pose_demos[0].goal_quaternion) < 1e-12
    info = pose_primitive.info
    assert info["n_demonstrations"] == 3 and info["fit_s"] > 0 and not info["aligned_goals"]


def test_with_goal_moves_either_part(pose_primitive):
    """with_goal changes the goal position and/or orientation and keeps both learned fields."""
    position = np.array([0.0, 0.2, -0.1])
    quaternion = quat.from_rotation_vector([0.0, 0.0, 1.0])
    both = pose_primitive.with_goal(position, quaternion)
    np.testing.assert_array_equal(both.goal_position, position)
    np.testing.assert_array_equal(both.goal_quaternion, quaternion)
    assert both.orientation.field is pose_primitive.orientation.field
    assert both.certified_margin == pose_primitive.certified_margin
    only_turned = pose_primitive.with_goal(quaternion=quaternion)
    np.testing.assert_array_equal(only_turned.goal_position, pose_primitive.goal_position)
    assert only_turned.position is pose_primitive.position


# --- rollouts --------------------------------------------------------------------------


def test_reproductions_are_unit_and_converge_from_each_demonstration_start(pose_primitive, pose_demos):
    """From every demonstration start both parts reach the goal pose; every quaternion is unit."""
    for demo in pose_demos:
        run = pose_primitive.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt,
                                     until_converged=True, tol=POSITION_TOL, angle_tol=ANGLE_TOL)
        assert isinstance(run, PoseRollout)
        m = len(run.t)
        for array, width in ((run.position, 3), (run.quaternion, 4), (run.linear_velocity, 3),
                             (run.angular_velocity, 3), (run.goal_position, 3), (run.goal_quaternion, 4)):
            assert array.shape == (m, width)
        assert_unit(run.quaternion)
        assert run.converged, demo.label
        assert run.final_distance <= POSITION_TOL and run.final_angle <= ANGLE_TOL


def test_fitted_primitive_reproduces_the_demonstrations(pose_primitive, pose_demos):
    """Mean errors over each demonstration: below 0.005 m in position and 0.02 rad in orientation.

    The spirals come from linear fields, which both model classes contain: measured about
    0.001 m (0.3 % of the 0.3 m start distance) and 0.004-0.005 rad (K = 3); the bounds leave
    a 4-5x margin.
    """
    for demo in pose_demos:
        run = pose_primitive.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt, demo.n_samples - 1)
        assert len(run.t) == demo.n_samples
        assert np.mean(np.linalg.norm(run.position - demo.position, axis=1)) < 0.005, demo.label
        assert np.mean(quat.distance(run.quaternion, demo.quaternion)) < 0.02, demo.label


def test_goal_change_and_push_mid_rollout_converge(pose_primitive, pose_demos):
    """Goal changes {step: (position, quaternion)} and pushes {step: (displacement, rotvec)} are followed."""
    demo = pose_demos[2]
    new_position = pose_primitive.goal_position + [0.1, -0.2, 0.05]
    new_quaternion = quat.multiply(quat.from_rotation_vector([0.5, 0.5, 0.0]), pose_primitive.goal_quaternion)
    last_quaternion = quat.multiply(quat.from_rotation_vector([0.0, -0.4, 0.3]), new_quaternion)
    push = (np.array([0.05, 0.0, -0.05]), np.array([0.0, 0.0, 0.7]))
    run = pose_primitive.rollout(
        demo.start_position, demo.start_quaternion, 0.01, until_converged=True, tol=POSITION_TOL, angle_tol=ANGLE_TOL,
        goal_changes={40: (new_position, new_quaternion), 90: (None, last_quaternion)},
        pushes={20: push, 120: (None, [0.6, 0.0, 0.0]), 130: ([0.0, 0.08, 0.0], None)},
    )
    assert run.converged
    assert len(run.t) > 131  # not stopped before the last event
    np.testing.assert_allclose(run.goal_position[39], pose_primitive.goal_position)
    np.testing.assert_allclose(run.goal_position[40], new_position)
    np.testing.assert_allclose(run.goal_position[-1], new_position)  # the orientation-only change keeps it
    np.testing.assert_allclose(run.goal_quaternion[40], new_quaternion)
    np.testing.assert_allclose(run.goal_quaternion[-1], last_quaternion)
    assert run.final_distance <= POSITION_TOL and run.final_angle <= ANGLE_TOL
    assert_unit(run.quaternion)
    # The pushes are visible: 0.07 m and 0.7 rad at step 20 against a few mm / mrad per step.
    assert np.linalg.norm(run.position[20] - run.position[19]) > 0.05
    assert quat.distance(run.quaternion[20], run.quaternion[19]) > 0.6


def test_until_converged_pads_the_part_that_converged_first(pose_primitive, pose_demos):
    """The part that reaches its goal first rests there (zero velocity) until the other one arrives."""
    demo = pose_demos[0]
    goal_p, goal_q = pose_primitive.goal_position, pose_primitive.goal_quaternion
    options = {"until_converged": True, "tol": POSITION_TOL, "angle_tol": ANGLE_TOL}
    # Position already at its goal, orientation far.
    turning = pose_primitive.rollout(goal_p, demo.start_quaternion, 0.01, **options)
    alone = pose_primitive.orientation.rollout(demo.start_quaternion, 0.01, until_converged=True, tol=ANGLE_TOL)
    assert len(turning.t) == len(alone.t) > 10
    np.testing.assert_array_equal(turning.position, np.broadcast_to(goal_p, turning.position.shape))
    np.testing.assert_array_equal(turning.linear_velocity, 0.0)
    np.testing.assert_allclose(turning.quaternion, alone.q)
    assert turning.converged
    # Orientation already at its goal, position far.
    moving = pose_primitive.rollout(demo.start_position, goal_q, 0.01, **options)
    assert len(moving.t) > 10 and moving.converged
    np.testing.assert_array_equal(moving.quaternion, np.broadcast_to(goal_q, moving.quaternion.shape))
    np.testing.assert_array_equal(moving.angular_velocity, 0.0)
    np.testing.assert_array_equal(moving.goal_quaternion, np.broadcast_to(goal_q, moving.goal_quaternion.shape))


def test_fixed_length_rollout_has_n_steps_plus_one_states(pose_primitive, pose_demos):
    """With n_steps both parts run exactly n_steps; converged reports whether both ended within tolerance."""
    demo = pose_demos[1]
    short = pose_primitive.rollout(demo.start_position, demo.start_quaternion, 0.01, 5)
    assert len(short.t) == 6 and not short.converged
    np.testing.assert_allclose(short.t, 0.01 * np.arange(6))


def test_velocities_are_the_fields_at_each_reproduced_pose(pose_primitive, pose_demos):
    """linear/angular velocity at step i are the fields at the pose of step i with the goal then in force.

    Includes the step before a push and the last step of a fixed-length rollout.
    """
    demo = pose_demos[1]
    new_position = pose_primitive.goal_position + [0.0, 0.1, 0.0]
    pose_primitive = PosePrimitive(pose_primitive.position.without_time_law(), pose_primitive.orientation.without_time_law())
    run = pose_primitive.rollout(demo.start_position, demo.start_quaternion, 0.01, 60,
                                 pushes={20: ([0.05, 0.0, 0.0], [0.0, 0.3, 0.0])},
                                 goal_changes={35: (new_position, None)})
    expected_v = np.array([pose_primitive.position.with_goal(g).velocity(x)
                           for x, g in zip(run.position, run.goal_position)])
    expected_omega = np.array([pose_primitive.orientation.with_goal(g).angular_velocity(q)
                               for q, g in zip(run.quaternion, run.goal_quaternion)])
    np.testing.assert_allclose(run.angular_velocity, expected_omega, atol=1e-12)
    wrong = np.flatnonzero(np.linalg.norm(run.linear_velocity - expected_v, axis=1) > 1e-9)
    assert wrong.size == 0, f"linear_velocity differs from the position field at steps {wrong.tolist()}"


def test_both_parts_follow_their_time_laws_on_one_clock(pose_primitive, pose_demos, tmp_path):
    """fit_pose learns a time law for each part; the rollout's velocities are the fields' times a factor in bounds."""
    from cdsp.timing.time_law import RHO_MAX, RHO_MIN

    assert pose_primitive.position.time_law is not None and pose_primitive.orientation.time_law is not None
    # the orientation part is coupled to its nominal reproduction, the position part is not
    assert pose_primitive.orientation.time_law.coupled and not pose_primitive.position.time_law.coupled
    demo = pose_demos[0]
    run = pose_primitive.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt, until_converged=True)
    field = pose_primitive.position.velocity(run.position)
    moving = np.linalg.norm(field, axis=1) > 1e-9
    ratio = np.linalg.norm(run.linear_velocity[moving], axis=1) / np.linalg.norm(field[moving], axis=1)
    assert ratio.min() >= RHO_MIN * (1 - 1e-9) and ratio.max() <= RHO_MAX * (1 + 1e-9)
    cosine = np.einsum("ni,ni->n", run.linear_velocity[moving], field[moving]) / (
        np.linalg.norm(run.linear_velocity[moving], axis=1) * np.linalg.norm(field[moving], axis=1))
    assert np.all(cosine > 1 - 1e-9)
    assert run.converged
    path = tmp_path / "timed_pose.json"
    cdsp.save(pose_primitive, path)
    loaded = cdsp.load(path)
    np.testing.assert_array_equal(loaded.position.time_law.level, pose_primitive.position.time_law.level)
    again = loaded.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt, 50)
    np.testing.assert_array_equal(again.position, pose_primitive.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt, 50).position)
    untimed = fit_pose(pose_demos, n_components=3, timing=False)
    assert untimed.position.time_law is None and untimed.orientation.time_law is None
    with pytest.raises(ParameterError, match="constant-metric"):
        fit_pose(pose_demos, n_components=3, method="gmr", timing=True)


@pytest.mark.parametrize(
    "events, match",
    [
        ({"goal_changes": {5: quat.IDENTITY}}, r"goal_changes\[5\] must be a pair"),
        ({"goal_changes": {5: ([0.0, 0.0, 0.0],)}}, r"goal_changes\[5\] must be a pair"),
        ({"pushes": {5: [0.1, 0.0, 0.0]}}, r"pushes\[5\] must be a pair"),
        ({"pushes": {5: np.zeros((2, 3))}}, r"pushes\[5\] must be a pair"),
        ({"pushes": {5: (None, [0.1, 0.0])}}, r"pushes\[5\]"),
        ({"pushes": {5: ([0.1, 0.0], None)}}, r"pushes\[5\]"),
        ({"goal_changes": {5: (None, [1.0, 1.0, 0.0, 0.0])}}, r"goal_changes\[5\] is not unit"),
        ({"goal_changes": {5: ([np.nan, 0.0, 0.0], None)}}, r"goal_changes\[5\]"),
    ],
    ids=["quaternion alone", "one element", "rotvec alone", "array not pair", "short rotvec",
         "short displacement", "non-unit goal", "NaN goal position"],
)
def test_bad_event_formats_raise_parameter_error(pose_primitive, events, match):
    """Events must be (position part, orientation part) pairs of the right shapes; else ParameterError."""
    with pytest.raises(ParameterError, match=match):
        pose_primitive.rollout(pose_primitive.goal_position, quat.IDENTITY, 0.01, 10, **events)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda p: p.rollout([0.0, 0.0, 0.0], [0.9, 0.1, 0.0, 0.0], 0.01, 5), "not unit"),
        (lambda p: p.rollout([0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0], 0.01, 5), "NaN"),
        (lambda p: p.rollout([0.0, np.nan, 0.0], quat.IDENTITY, 0.01, 5), "NaN"),
        (lambda p: p.rollout([0.0, 0.0], quat.IDENTITY, 0.01, 5), r"shape \(3,\)"),
        (lambda p: p.rollout([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.01, 5), r"shape \(\.\.\., 4\)"),
        (lambda p: p.rollout([0.0, 0.0, 0.0], quat.IDENTITY, -0.01, 5), "dt must be a positive"),
        (lambda p: p.rollout([0.0, 0.0, 0.0], quat.IDENTITY, 0.01), "n_steps"),
        (lambda p: p.twist([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0]), "not unit"),
        (lambda p: p.twist([0.0, 0.0, np.inf], quat.IDENTITY), "NaN or inf"),
        (lambda p: p.with_goal(position=[1.0, 2.0]), r"shape \(3,\)"),
    ],
    ids=["non-unit start", "NaN start quaternion", "NaN start position", "position shape", "quaternion shape",
         "negative dt", "no n_steps", "twist non-unit", "twist inf", "goal shape"],
)
def test_bad_inputs_raise_parameter_error(pose_primitive, call, match):
    """Non-unit or NaN quaternions, NaN positions and wrong shapes raise ParameterError naming the problem."""
    with pytest.raises(ParameterError, match=match) as info:
        call(pose_primitive)
    assert isinstance(info.value, cdsp.CdspError)


def test_constructor_refuses_mismatched_parts(pose_primitive, spiral2d):
    """A pose primitive needs a 3-D position part and an OrientationPrimitive."""
    planar = cdsp.fit(spiral2d, n_components=1, refine=False)
    with pytest.raises(ParameterError, match="3-D position"):
        PosePrimitive(planar, pose_primitive.orientation)
    with pytest.raises(ParameterError, match="OrientationPrimitive"):
        PosePrimitive(pose_primitive.position, pose_primitive.position)


# --- files -----------------------------------------------------------------------------


def test_save_load_round_trip_gives_identical_twists(pose_primitive, tmp_path):
    """cdsp.save/cdsp.load of a pose primitive gives the same goals and twists, bit for bit."""
    path = cdsp.save(pose_primitive, tmp_path / "pose.json")
    assert json.loads(path.read_text())["kind"] == "pose"
    loaded = cdsp.load(path)
    assert isinstance(loaded, PosePrimitive)
    np.testing.assert_array_equal(loaded.goal_position, pose_primitive.goal_position)
    np.testing.assert_array_equal(loaded.goal_quaternion, pose_primitive.goal_quaternion)
    for x, q in zip(*random_poses(20, 1)):
        for mine, theirs in zip(loaded.twist(x, q), pose_primitive.twist(x, q)):
            np.testing.assert_array_equal(mine, theirs)
    assert loaded.info == pose_primitive.info
    assert loaded.certified_margin == pose_primitive.certified_margin


def _negate_a(model: dict) -> None:
    model["a"] = (-np.asarray(model["a"])).tolist()


@pytest.mark.parametrize(
    "tamper",
    [
        lambda m: _negate_a(m["position"]["model"]),
        lambda m: _negate_a(m["orientation"]["field"]["model"]),
    ],
    ids=["position field", "orientation field"],
)
def test_tampered_pose_file_is_refused(pose_primitive, tmp_path, tamper):
    """A file whose position or orientation field was made non-contracting is refused with ModelFileError."""
    path = cdsp.save(pose_primitive, tmp_path / "pose.json")
    document = json.loads(path.read_text())
    tamper(document["model"])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="contraction check"):
        cdsp.load(path)


# --- fitting ---------------------------------------------------------------------------


def test_fit_pose_holds_a_constant_orientation(pose_demos, tmp_path):
    """Demonstrations that keep one orientation get hold_orientation (at hold_rate) and still converge."""
    goal_q = pose_demos[0].goal_quaternion
    held = [dataclasses.replace(d, quaternion=np.broadcast_to(goal_q, d.quaternion.shape)) for d in pose_demos]
    model = fit_pose(held, n_components=3, hold_rate=1.5)
    assert model.orientation.info.get("hold") is True and model.certified
    np.testing.assert_allclose(model.orientation.field.rate, 1.5)
    start_q = quat.multiply(quat.from_rotation_vector([0.0, 2.5, 0.0]), goal_q)
    run = model.rollout(held[0].start_position, start_q, 0.01, until_converged=True,
                        tol=POSITION_TOL, angle_tol=ANGLE_TOL)
    assert run.converged and run.final_angle <= ANGLE_TOL
    loaded = cdsp.load(cdsp.save(model, tmp_path / "held.json"))
    np.testing.assert_array_equal(loaded.twist(held[0].start_position, start_q)[1],
                                  model.twist(held[0].start_position, start_q)[1])


def test_fit_pose_with_align_goals(pose_demos):
    """Different final orientations are refused, then learned with align_goals: goal = mean, each reproduced."""
    turns = quat.from_rotation_vector(np.random.default_rng(2).normal(scale=0.3, size=(3, 3)))
    demos = [dataclasses.replace(d, quaternion=quat.multiply(u, d.quaternion)) for d, u in zip(pose_demos, turns)]
    with pytest.raises(DemonstrationError, match="align_goals=True"):
        fit_pose(demos, n_components=3)
    model = fit_pose(demos, n_components=3, align_goals=True, max_goal_angle=float("inf"))  # turns beyond the default 0.35 rad
    finals = np.stack([d.goal_quaternion for d in demos])
    assert quat.distance(model.goal_quaternion, mean_quaternion(finals)) < 1e-12
    assert model.info["aligned_goals"] and model.info["orientation_goal_spread_rad"] > 0.05
    for demo in demos:
        run = model.with_goal(demo.goal_position, demo.goal_quaternion).rollout(
            demo.start_position, demo.start_quaternion, demo.mean_dt, demo.n_samples - 1)
        assert np.mean(quat.distance(run.quaternion, demo.quaternion)) < 0.02, demo.label


# --- real recordings ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "options",
    [pytest.param({"n_components": 3}, id="K=3"), pytest.param({}, id="defaults", marks=pytest.mark.slow)],
)
def test_fit_pose_on_real_pouring_recordings(options):
    """pouring.npy: every reproduction, with the demonstration's own final pose as goal, converges.

    9 recordings of 1000 samples in cm on a 10 s clock; they end at one position but at
    orientations up to 0.18 rad apart, hence align_goals. Converged means within 0.1 cm
    and 1e-3 rad; every quaternion stays unit.
    """
    demos = load_robottasks("pouring")
    with pytest.raises(DemonstrationError, match="different orientations"):
        fit_pose(demos, **options)
    tic = time.perf_counter()
    model = fit_pose(demos, align_goals=True, **options)
    fit_s = time.perf_counter() - tic
    assert model.certified and model.certified_margin < 0
    assert model.info["aligned_goals"] and model.info["fit_s"] <= fit_s
    for demo in demos:
        run = model.with_goal(demo.goal_position, demo.goal_quaternion).rollout(
            demo.start_position, demo.start_quaternion, demo.mean_dt, until_converged=True,
            tol=ROBOTTASKS_POSITION_TOL, angle_tol=ANGLE_TOL)
        assert_unit(run.quaternion)
        assert run.converged, (demo.label, run.final_distance, run.final_angle)
        assert run.final_distance <= ROBOTTASKS_POSITION_TOL and run.final_angle <= ANGLE_TOL
