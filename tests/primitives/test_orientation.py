"""Tests of cdsp.primitives.orientation: the tangent-space field at the goal, its rollouts, fitting and files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cdsp
from cdsp.data.pose_demonstration import PoseDemonstration, mean_quaternion
from cdsp.exceptions import DemonstrationError, ModelFileError, ParameterError
from cdsp.learn.orientation import (
    common_orientation,
    fit_orientation,
    tangent_demonstrations,
)
from cdsp.primitives.orientation import (
    OrientationPrimitive,
    hold_orientation,
    left_jacobian,
)
from cdsp.spaces import quaternion as quat

#: The convergence tolerance the issue asks for [rad].
GOAL_TOL = 1e-3


@pytest.fixture(scope="module")
def primitive(pose_demos):
    """An orientation primitive fitted on the synthetic spirals (K = 3, about 0.3 s)."""
    return fit_orientation(pose_demos, n_components=3)


def random_quaternions(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def near_half_turns(goal: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Orientations between pi - 1e-2 and exactly pi rad from ``goal``, about random axes."""
    axes = np.random.default_rng(seed).normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.pi - np.concatenate([[0.0, 1e-12], np.geomspace(1e-9, 1e-2, n - 2)])
    return quat.multiply(goal, quat.from_rotation_vector(axes * angles[:, None]))


def rotated(demos, turns):
    """The demonstrations rotated in the world frame, one turn (unit quaternion) each."""
    return [dataclasses.replace(d, quaternion=quat.multiply(turn, d.quaternion)) for d, turn in zip(demos, turns)]


# --- the exponential map -------------------------------------------------------------


def test_left_jacobian_matches_numerical_derivative_of_scipy_exp():
    """J(e) edot is the world-frame rate of Exp(e): checked column by column against scipy's from_rotvec."""
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(9, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # Zero, both sides of the series switch (1e-6), ordinary angles and close to pi.
    norms = np.array([0.0, 1e-9, 9e-7, 1.1e-6, 1e-3, 0.5, 1.7, 2.9, np.pi - 1e-3])
    h = 1e-5
    for e in directions * norms[:, None]:
        numerical = np.empty((3, 3))
        for j in range(3):
            step = h * np.eye(3)[j]
            turn = Rotation.from_rotvec(e + step) * Rotation.from_rotvec(e - step).inv()
            numerical[:, j] = turn.as_rotvec() / (2 * h)
        np.testing.assert_allclose(left_jacobian(e), numerical, atol=1e-8, err_msg=f"|e| = {np.linalg.norm(e)}")
    batch = directions * norms[:, None]
    assert left_jacobian(batch).shape == (9, 3, 3)
    np.testing.assert_allclose(left_jacobian(batch)[5], left_jacobian(batch[5]))


def test_angular_velocity_is_the_rate_of_the_reproduced_quaternion(primitive):
    """omega(q) equals the finite-difference angular velocity of q = q* exp(e/2) with e moving along f."""
    goal = primitive.goal
    starts = np.concatenate([random_quaternions(30, 1), near_half_turns(goal, 5, 2)[2:]])
    e = primitive.tangent(starts)
    edot = primitive.field.velocity(e)
    h = 1e-6
    q_minus = quat.multiply(goal, quat.exp(0.5 * (e - h * edot)))
    q_plus = quat.multiply(goal, quat.exp(0.5 * (e + h * edot)))
    numerical = quat.angular_velocity(q_minus, q_plus, 2 * h)
    omega = primitive.angular_velocity(starts)
    assert omega.shape == (len(starts), 3)
    scale = np.linalg.norm(numerical, axis=1, keepdims=True)
    np.testing.assert_allclose(omega / scale, numerical / scale, atol=1e-7)
    # One orientation gives one vector, the same as in a batch; at the goal it vanishes.
    np.testing.assert_allclose(primitive.angular_velocity(starts[3]), omega[3])
    np.testing.assert_allclose(primitive.angular_velocity(goal), 0.0, atol=1e-12)


# --- rollouts --------------------------------------------------------------------------


def test_reproductions_are_unit_and_converge_from_each_demonstration_start(primitive, pose_demos):
    """From every demonstration start the reproduction stays on S^3 and ends within 1e-3 rad of the goal."""
    starts = np.stack([d.start_quaternion for d in pose_demos])
    run = primitive.rollout(starts, pose_demos[0].mean_dt, until_converged=True, tol=GOAL_TOL)
    assert run.q.shape == (len(run.t), len(starts), 4)
    assert np.max(np.abs(np.linalg.norm(run.q, axis=-1) - 1.0)) < 1e-12
    assert run.converged and run.final_angle <= GOAL_TOL
    assert np.all(quat.distance(run.q[-1], primitive.goal[None, :]) <= GOAL_TOL)
    # Without the time law the rollout's angular velocity is the primitive's at each reproduced orientation.
    field_only = primitive.without_time_law()
    run = field_only.rollout(starts, pose_demos[0].mean_dt, until_converged=True, tol=GOAL_TOL)
    assert run.converged and field_only.time_law is None
    np.testing.assert_allclose(run.angular_velocity[:, 1], primitive.angular_velocity(run.q[:, 1]), atol=1e-12)


def test_converges_from_100_random_orientations_including_half_turns(primitive):
    """80 uniform random starts and 20 at or within 1e-2 rad of the half-turn all reach the goal."""
    starts = np.concatenate([random_quaternions(80, 3), near_half_turns(primitive.goal, 20, 4)])
    assert np.max(quat.distance(starts[80:], primitive.goal[None, :])) == pytest.approx(np.pi)
    run = primitive.rollout(starts, 0.01, until_converged=True, tol=GOAL_TOL)
    assert len(run.t) < 200_000
    assert np.max(np.abs(np.linalg.norm(run.q, axis=-1) - 1.0)) < 1e-12
    final = quat.distance(run.q[-1], primitive.goal[None, :])
    assert run.converged and np.all(final <= GOAL_TOL), np.sort(final)[-5:]


def test_rollout_of_many_starts_equals_the_single_rollouts(primitive):
    """Rolling out p starts together gives the same trajectories as p separate rollouts."""
    starts = random_quaternions(3, 5)
    together = primitive.rollout(starts, 0.01, n_steps=50)
    for i, start in enumerate(starts):
        alone = primitive.rollout(start, 0.01, n_steps=50)
        assert alone.q.shape == (51, 4)
        np.testing.assert_allclose(together.q[:, i], alone.q, atol=1e-14)
        np.testing.assert_allclose(together.angular_velocity[:, i], alone.angular_velocity, atol=1e-12)


def test_goal_change_mid_rollout_converges_to_the_new_goal(primitive, pose_demos):
    """A new goal at step 40 is followed without a jump in orientation, and reached."""
    new_goal = quat.multiply(quat.from_rotation_vector([0.0, 1.2, -0.4]), primitive.goal)
    start = pose_demos[1].start_quaternion
    run = primitive.rollout(start, 0.01, until_converged=True, tol=GOAL_TOL, goal_changes={40: new_goal})
    assert run.converged
    assert quat.distance(run.q[-1], new_goal) <= GOAL_TOL
    np.testing.assert_allclose(run.goal[39], primitive.goal)
    np.testing.assert_allclose(run.goal[40], new_goal)
    np.testing.assert_allclose(run.goal[-1], new_goal)
    steps = quat.distance(run.q[1:], run.q[:-1])
    assert steps[39] < 2 * steps[38] + 1e-9  # changing the goal does not rotate the body
    assert np.max(np.abs(np.linalg.norm(run.q, axis=-1) - 1.0)) < 1e-12
    moved = primitive.with_goal(new_goal)
    late = run.t >= primitive.time_law.duration  # the law has ended: the field itself
    assert late.sum() > 10
    np.testing.assert_allclose(run.angular_velocity[late], moved.angular_velocity(run.q[late]), atol=1e-12)


def test_reproduced_quaternions_stay_sign_continuous_across_a_goal_change(primitive, pose_demos):
    """The reproduced sequence has <q_i, q_i+1> > 0 at every step, also when the new goal is given as -q.

    q and -q are one rotation, so a goal handed over with the other sign (or a goal change
    while far from the goal) must not flip the sign of the output: downstream code that
    differences or interpolates quaternion components would see a half-turn.
    """
    new_goal = -quat.multiply(quat.from_rotation_vector([0.0, 0.5, 0.0]), primitive.goal)
    run = primitive.rollout(pose_demos[0].start_quaternion, 0.01, until_converged=True, tol=GOAL_TOL,
                            goal_changes={40: new_goal})
    assert run.converged
    flips = np.flatnonzero(np.einsum("ij,ij->i", run.q[1:], run.q[:-1]) <= 0.0)
    assert flips.size == 0, f"the reproduced quaternion changes sign after steps {flips.tolist()}"


def test_push_mid_rollout_still_converges(primitive, pose_demos):
    """A 0.9 rad push at step 30 rotates the orientation by exactly that, and the goal is still reached."""
    start = pose_demos[0].start_quaternion
    push = np.array([0.9, 0.0, 0.0])
    plain = primitive.rollout(start, 0.01, n_steps=31)
    run = primitive.rollout(start, 0.01, until_converged=True, tol=GOAL_TOL, pushes={30: push})
    np.testing.assert_allclose(run.q[:30], plain.q[:30], atol=1e-14)
    expected = quat.multiply(quat.from_rotation_vector(push), plain.q[30])  # world-frame push
    assert quat.distance(run.q[30], expected) < 1e-12
    assert run.converged and run.final_angle <= GOAL_TOL


def test_until_converged_does_not_stop_before_the_last_event(primitive):
    """A rollout started at the goal keeps running until a late push has been recovered from."""
    run = primitive.rollout(primitive.goal, 0.01, until_converged=True, tol=GOAL_TOL, pushes={100: [0.0, 0.5, 0.0]})
    assert len(run.t) > 101 and run.converged


# --- goals and certificate -------------------------------------------------------------


def test_with_goal_keeps_the_field_and_the_certificate(primitive):
    """with_goal turns the whole field: omega_new(g' g^-1 q) = R(g' g^-1) omega(q), same certificate."""
    turn = quat.from_rotation_vector([0.4, -1.1, 0.2])
    new_goal = quat.multiply(turn, primitive.goal)
    original = primitive.goal.copy()
    moved = primitive.with_goal(new_goal)
    assert moved.field is primitive.field
    assert moved.certified and moved.certified_margin == primitive.certified_margin < 0
    np.testing.assert_allclose(moved.goal, new_goal)
    q = random_quaternions(10, 6)
    expected = primitive.angular_velocity(q) @ quat.to_matrix(turn).T
    np.testing.assert_allclose(moved.angular_velocity(quat.multiply(turn, q)), expected, atol=1e-10)
    np.testing.assert_array_equal(primitive.goal, original)  # a new primitive; the original keeps its goal


def test_fitted_primitive_reproduces_the_demonstrations(primitive, pose_demos):
    """Mean orientation error over each demonstration below 0.02 rad, and well below a straight turn-back.

    The spirals come from a linear field, which the model class contains, so only the fit
    errs: measured 0.004-0.005 rad per demonstration (K = 3), against 0.04-0.13 rad for
    hold_orientation (edot = -3 e, the spirals' decay without their rotation). The bound 0.02 rad
    (1.1 degrees, 1.3 % of the 1.5 rad initial angle) leaves a 4x margin.
    """
    assert primitive.certified and primitive.certified_margin < 0
    baseline = hold_orientation(primitive.goal, rate=3.0)
    for demo in pose_demos:
        run = primitive.rollout(demo.start_quaternion, demo.mean_dt, n_steps=demo.n_samples - 1)
        straight = baseline.rollout(demo.start_quaternion, demo.mean_dt, n_steps=demo.n_samples - 1)
        error = float(np.mean(quat.distance(run.q, demo.quaternion)))
        straight_error = float(np.mean(quat.distance(straight.q, demo.quaternion)))
        assert error < 0.02, (demo.label, error)
        assert error < 0.25 * straight_error, (demo.label, error, straight_error)


# --- fitting ---------------------------------------------------------------------------


def test_fit_refuses_different_final_orientations_unless_aligned(pose_demos):
    """Demonstrations ending 0.3 rad apart are refused with a message that names align_goals."""
    turns = quat.from_rotation_vector([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.3, 0.0]])
    with pytest.raises(DemonstrationError, match="different orientations.*align_goals=True") as info:
        fit_orientation(rotated(pose_demos, turns), n_components=3)
    assert info.value.index == 2


def test_align_goals_learns_each_demonstration_relative_to_its_own_goal(primitive, pose_demos):
    """With align_goals the goal is the mean final orientation and each motion is learned relative to its own.

    Rotating every demonstration in the world frame leaves conj(own goal) q unchanged, so the
    learned field must be the one learned from the unrotated demonstrations.
    """
    turns = quat.from_rotation_vector(np.random.default_rng(7).normal(scale=0.4, size=(3, 3)))
    demos = rotated(pose_demos, turns)
    finals = np.stack([d.goal_quaternion for d in demos])
    assert np.max(quat.distance(finals, finals[0][None, :])) > 0.3
    aligned = fit_orientation(demos, n_components=3, align_goals=True, max_goal_angle=float("inf"))  # turns beyond the default 0.35 rad
    assert quat.distance(aligned.goal, mean_quaternion(finals)) < 1e-12
    assert aligned.info["aligned_goals"] and aligned.info["goal_spread_rad"] > 0.1
    e = np.random.default_rng(8).normal(size=(20, 3))
    np.testing.assert_allclose(aligned.field.velocity(e), primitive.field.velocity(e), rtol=1e-6, atol=1e-9)
    for demo in demos:
        own = aligned.with_goal(demo.goal_quaternion)
        run = own.rollout(demo.start_quaternion, demo.mean_dt, n_steps=demo.n_samples - 1)
        assert np.mean(quat.distance(run.q, demo.quaternion)) < 0.02, demo.label


def test_common_orientation_without_align_repeats_the_first_goal(pose_demos):
    """Without align every demonstration is expressed relative to one goal; with it, relative to its own."""
    goal, goals = common_orientation(pose_demos, False, 1e-6)
    np.testing.assert_allclose(goals, np.broadcast_to(goal, (3, 4)))
    with pytest.raises(DemonstrationError, match="at least one"):
        common_orientation([], True, 1e-6)
    with pytest.raises(DemonstrationError, match="expected a PoseDemonstration"):
        common_orientation([pose_demos[0].position_demonstration()], False, 1e-6)


def test_fit_refuses_demonstrations_that_hold_one_orientation(pose_demos):
    """Demonstrations that keep one orientation (jitter below 1e-3 rad) are refused, pointing to hold_orientation."""
    rng = np.random.default_rng(9)
    goal = pose_demos[0].goal_quaternion
    held = []
    for demo in pose_demos:
        jitter = rng.normal(scale=1e-4, size=(demo.n_samples, 3))
        jitter[-1] = 0.0
        held.append(dataclasses.replace(demo, quaternion=quat.multiply(goal, quat.from_rotation_vector(jitter))))
    with pytest.raises(DemonstrationError, match="hold_orientation"):
        fit_orientation(held, n_components=3)


def test_hold_orientation_turns_straight_back_and_converges():
    """hold_orientation: omega = -rate * (world rotation vector from the goal); every start reaches the goal."""
    goal = quat.from_rotation_vector([1.0, 0.2, -2.0])
    held = hold_orientation(goal, rate=2.0)
    assert held.certified and held.certified_margin < 0 and held.info["hold"]
    starts = np.concatenate([random_quaternions(40, 10), near_half_turns(goal, 10, 11)])
    offsets = quat.to_rotation_vector(quat.multiply(starts, quat.conjugate(goal)))
    np.testing.assert_allclose(held.angular_velocity(starts), -2.0 * offsets, atol=1e-10)
    run = held.rollout(starts, 0.01, until_converged=True, tol=GOAL_TOL)
    assert run.converged and run.final_angle <= GOAL_TOL
    assert np.max(np.abs(np.linalg.norm(run.q, axis=-1) - 1.0)) < 1e-12
    with pytest.raises(ParameterError, match="rate"):
        hold_orientation(goal, rate=0.0)


def test_tangent_demonstrations_do_not_wrap_at_the_half_turn():
    """A motion starting 1.4 pi from the goal gives a continuous e with |e| = angle, not a jump at pi."""
    goal = quat.from_rotation_vector([0.2, 0.1, -0.3])
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    t = np.linspace(0.0, 2.0, 300)
    angle = 1.4 * np.pi * (1.0 - t / 2.0) ** 2
    q = quat.multiply(goal, quat.from_rotation_vector(angle[:, None] * axis))
    demo = PoseDemonstration(t, np.zeros((300, 3)) + t[:, None], q, label="long turn")
    # The shortest-arc errors do jump at the half-turn: the property below is not vacuous.
    shortest = demo.tangent_vectors(goal)
    assert np.max(np.linalg.norm(np.diff(shortest, axis=0), axis=1)) > np.pi
    (tangent,) = tangent_demonstrations([demo], goal)
    np.testing.assert_allclose(tangent.x, angle[:, None] * axis, atol=1e-9)
    np.testing.assert_array_equal(tangent.goal, np.zeros(3))
    assert np.max(np.linalg.norm(np.diff(tangent.x, axis=0), axis=1)) <= 1.01 * np.max(np.abs(np.diff(angle)))
    # A recorder that stored -q for the whole motion describes the same motion.
    (flipped,) = tangent_demonstrations([PoseDemonstration(t, demo.position, -q)], goal)
    np.testing.assert_allclose(flipped.x, tangent.x, atol=1e-12)


def test_tangent_demonstrations_use_each_demonstrations_own_goal(pose_demos):
    """With one goal per demonstration, e ends at 0 for each and equals the spirals' e."""
    turns = quat.from_rotation_vector(np.random.default_rng(12).normal(scale=0.5, size=(3, 3)))
    demos = rotated(pose_demos, turns)
    goals = np.stack([d.goal_quaternion for d in demos])
    own = tangent_demonstrations(demos, goals)
    reference = tangent_demonstrations(pose_demos, pose_demos[0].goal_quaternion)
    for mine, theirs in zip(own, reference):
        np.testing.assert_allclose(mine.x, theirs.x, atol=1e-12)
        np.testing.assert_allclose(mine.x[-1], 0.0, atol=1e-15)


# --- files -----------------------------------------------------------------------------


def test_save_load_round_trip_gives_identical_angular_velocities(primitive, tmp_path):
    """cdsp.save/cdsp.load of orientation primitives (fitted and hold) gives the same numbers exactly."""
    q = np.concatenate([random_quaternions(20, 13), near_half_turns(primitive.goal, 3, 14)])
    for model in (primitive, hold_orientation(primitive.goal, rate=1.5)):
        path = cdsp.save(model, tmp_path / "orientation.json")
        assert json.loads(path.read_text())["kind"] == "orientation"
        loaded = cdsp.load(path)
        assert isinstance(loaded, OrientationPrimitive)
        np.testing.assert_array_equal(loaded.goal, model.goal)
        np.testing.assert_array_equal(loaded.angular_velocity(q), model.angular_velocity(q))
        assert loaded.certified_margin == model.certified_margin
        assert loaded.info == model.info


def _negate_a(model: dict) -> None:
    model["a"] = (-np.asarray(model["a"])).tolist()


@pytest.mark.parametrize(
    "tamper, match",
    [
        (lambda m: _negate_a(m["field"]["model"]), "contraction check"),
        (lambda m: m.__setitem__("goal", [1.0, 1.0, 0.0, 0.0]), "not unit"),
        (lambda m: m["field"]["model"].__setitem__("goal", [0.1, 0.0, 0.0]), "e = 0"),
        (lambda m: m.pop("field"), "field"),
    ],
    ids=["non-contracting a", "non-unit goal", "field off zero", "no field"],
)
def test_tampered_orientation_file_is_refused(primitive, tmp_path, tamper, match):
    """A file whose field no longer contracts (or is otherwise inconsistent) is refused with ModelFileError."""
    path = cdsp.save(primitive, tmp_path / "orientation.json")
    document = json.loads(path.read_text())
    tamper(document["model"])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match=match):
        cdsp.load(path)


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda p: p.angular_velocity([1.0, 1.0, 0.0, 0.0]), "not unit"),
        (lambda p: p.angular_velocity([1.0, 0.0, 0.0]), r"shape \(\.\.\., 4\)"),
        (lambda p: p.tangent(np.ones((2, 2, 4)) / 2.0), r"shape \(4,\) or \(n, 4\)"),
        (lambda p: p.rollout([np.nan, 0.0, 0.0, 1.0], 0.01, 5), "NaN"),
        (lambda p: p.rollout([0.5, 0.5, 0.5, 0.6], 0.01, 5), "q0 is not unit"),
        (lambda p: p.rollout("wxyz", 0.01, 5), "numeric"),
        (lambda p: p.rollout(quat.IDENTITY, 0.0, 5), "dt must be a positive"),
        (lambda p: p.rollout(quat.IDENTITY, np.nan, 5), "dt must be a positive"),
        (lambda p: p.rollout(quat.IDENTITY, 0.01), "n_steps"),
        (lambda p: p.rollout(quat.IDENTITY, 0.01, -1), "n_steps"),
        (lambda p: p.rollout(quat.IDENTITY, 0.01, 5, pushes={2: [0.1, 0.0]}), r"pushes\[2\]"),
        (lambda p: p.rollout(quat.IDENTITY, 0.01, 5, pushes={2: [np.inf, 0.0, 0.0]}), r"pushes\[2\]"),
        (lambda p: p.rollout(quat.IDENTITY, 0.01, 5, goal_changes={2: [2.0, 0.0, 0.0, 0.0]}), r"goal_changes\[2\]"),
        (lambda p: p.rollout(quat.IDENTITY, 0.01, 5, goal_changes={2: np.tile(quat.IDENTITY, (2, 1))}),
         r"goal_changes\[2\]"),
    ],
    ids=[
        "omega non-unit", "omega shape", "tangent 3-D batch", "q0 NaN", "q0 non-unit", "q0 text", "dt zero",
        "dt NaN", "no n_steps", "negative n_steps", "push shape", "push inf", "goal change non-unit",
        "goal change batch",
    ],
)
def test_bad_inputs_raise_parameter_error(primitive, call, match):
    """Non-unit, NaN or misshapen quaternions and bad steps or events raise ParameterError naming the input."""
    with pytest.raises(ParameterError, match=match) as info:
        call(primitive)
    assert isinstance(info.value, cdsp.CdspError)


def test_constructor_refuses_unusable_fields_and_goals(primitive, spiral2d):
    """A field that is not 3-D, not centred at e = 0, or a goal that is not one unit quaternion is refused."""
    with pytest.raises(ParameterError, match="3-D"):
        OrientationPrimitive(cdsp.fit(spiral2d, n_components=1, refine=False), quat.IDENTITY)
    with pytest.raises(ParameterError, match="e = 0"):
        OrientationPrimitive(primitive.field.with_goal([0.1, 0.0, 0.0]), quat.IDENTITY)
    with pytest.raises(ParameterError, match=r"shape \(4,\)"):
        OrientationPrimitive(primitive.field, np.tile(quat.IDENTITY, (2, 1)))
    with pytest.raises(cdsp.CdspError, match="not unit"):
        primitive.with_goal([1.0, 0.0, 0.0, 1.0])


def test_goal_is_read_only_and_copied(primitive):
    """The goal array cannot be written, and changing the caller's array later does not move the goal."""
    with pytest.raises(ValueError):
        primitive.goal[0] = 0.0
    goal = quat.from_rotation_vector([0.1, 0.2, 0.3])
    moved = primitive.with_goal(goal)
    goal[:] = quat.IDENTITY
    assert quat.distance(moved.goal, quat.from_rotation_vector([0.1, 0.2, 0.3])) < 1e-15


def test_single_demonstration_fits(pose_demos):
    """fit_orientation accepts one PoseDemonstration (not in a list) and returns a certified primitive."""
    demo = pose_demos[2]
    model = fit_orientation(demo, n_components=2)
    assert model.certified and model.info["n_demonstrations"] == 1
    run = model.rollout(demo.start_quaternion, demo.mean_dt, until_converged=True, tol=GOAL_TOL)
    assert run.converged


def test_single_quaternion_fast_path_matches_the_batched_one(pose_demos):
    """The scalar path used at every control tick gives the batched path's angular velocity."""
    from cdsp.learn.orientation import fit_orientation

    primitive = fit_orientation(pose_demos, n_components=3)
    rng = np.random.default_rng(5)
    qs = rng.normal(size=(50, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    qs[0] = primitive.goal
    qs[1] = -primitive.goal
    batched = primitive.angular_velocity(qs)
    single = np.array([primitive.angular_velocity(q) for q in qs])
    np.testing.assert_allclose(single, batched, atol=1e-12, rtol=1e-10)
    with pytest.raises(ParameterError, match="unit"):
        primitive.angular_velocity([1.0, 0.1, 0.0, 0.0])
    with pytest.raises(ParameterError, match="4 numbers"):
        primitive.angular_velocity(["a", 0, 0, 0])
