"""Tests of cdsp.timing.time_law: the demonstrations' timing as a bounded speed factor on a certified field."""

from __future__ import annotations

import json

import numpy as np
import pytest

import cdsp
from cdsp.datasets.synthetic_orientation import synthetic_orientation_motions
from cdsp.exceptions import ParameterError
from cdsp.learn.orientation import fit_orientation
from cdsp.learn.time_law import fit_time_law
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.spaces import quaternion as quat
from cdsp.timing.time_law import RHO_MAX, RHO_MIN, TimeLaw, lyapunov


@pytest.fixture(scope="module")
def rest_to_rest():
    """A synthetic motion whose demonstrations start and end at rest (minimum-jerk time law)."""
    motion = synthetic_orientation_motions(n_motions=1)[0]
    return motion, fit_orientation(list(motion.demos), n_components=3)


def test_the_time_law_brings_the_demonstrations_timing(rest_to_rest):
    """From each demonstration's start the timed rollout is much closer in time than the field alone."""
    motion, primitive = rest_to_rest
    assert primitive.time_law is not None
    field_only = primitive.without_time_law()
    timed, untimed = [], []
    for demo in motion.demos:
        n = demo.n_samples
        timed.append(np.mean(quat.distance(primitive.rollout(demo.start_quaternion, demo.mean_dt, n - 1).q, demo.quaternion)))
        untimed.append(np.mean(quat.distance(field_only.rollout(demo.start_quaternion, demo.mean_dt, n - 1).q, demo.quaternion)))
    assert np.mean(timed) < 0.6 * np.mean(untimed), (timed, untimed)


def test_the_factor_stays_within_its_bounds_and_ends_with_the_law(rest_to_rest):
    """Uncoupled, the rollout's velocity is rho times the field's, rho in [rho_min, rho_max]; 1 after the duration."""
    motion, coupled = rest_to_rest
    primitive = coupled.with_time_law(coupled.time_law.without_coupling())
    assert coupled.time_law.coupled and not primitive.time_law.coupled
    starts = np.stack([d.start_quaternion for d in motion.demos])
    run = primitive.rollout(starts, 0.01, until_converged=True, tol=1e-4)
    field = primitive.angular_velocity(run.q.reshape(-1, 4)).reshape(run.angular_velocity.shape)
    speed, field_speed = np.linalg.norm(run.angular_velocity, axis=-1), np.linalg.norm(field, axis=-1)
    moving = field_speed > 1e-9
    rho = speed[moving] / field_speed[moving]
    assert rho.min() >= RHO_MIN * (1 - 1e-9) and rho.max() <= RHO_MAX * (1 + 1e-9)
    parallel = np.einsum("...i,...i->...", run.angular_velocity, field)[moving] / (speed[moving] * field_speed[moving])
    assert np.all(parallel > 1 - 1e-9)  # the path is the field's: only the speed changes
    late = run.t >= primitive.time_law.duration
    np.testing.assert_allclose(run.angular_velocity[late], field[late], atol=1e-12)
    assert rho.min() < 0.2  # the demonstrations rest at the start: the law waits there


def test_timed_rollouts_converge_from_random_orientations_and_stay_unit(rest_to_rest):
    _, primitive = rest_to_rest
    starts = np.random.default_rng(0).normal(size=(50, 4))
    starts /= np.linalg.norm(starts, axis=1, keepdims=True)
    run = primitive.rollout(starts, 0.01, until_converged=True, tol=1e-3)
    assert run.converged
    assert np.max(np.abs(np.linalg.norm(run.q, axis=-1) - 1.0)) < 1e-12


def test_a_batch_of_starts_equals_the_single_timed_rollouts(rest_to_rest):
    _, primitive = rest_to_rest
    starts = np.random.default_rng(1).normal(size=(3, 4))
    starts /= np.linalg.norm(starts, axis=1, keepdims=True)
    together = primitive.rollout(starts, 0.01, n_steps=80)
    for i, start in enumerate(starts):
        np.testing.assert_allclose(together.q[:, i], primitive.rollout(start, 0.01, n_steps=80).q, atol=1e-13)


def test_a_shorter_duration_speeds_the_rollout_up(rest_to_rest):
    motion, primitive = rest_to_rest
    start = motion.demos[0].start_quaternion
    normal = primitive.rollout(start, 0.01, until_converged=True, tol=1e-3)
    fast = primitive.rollout(start, 0.01, until_converged=True, tol=1e-3, duration=0.5 * primitive.time_law.duration)
    halfway = int(0.5 * primitive.time_law.duration / 0.01)
    assert quat.distance(fast.q[halfway], primitive.goal) < quat.distance(normal.q[halfway], primitive.goal)
    with pytest.raises(ParameterError, match="duration"):
        primitive.rollout(start, 0.01, 10, duration=0.0)


def test_the_level_is_the_progress_along_the_fields_path(rest_to_rest):
    """A demonstration that is the field's own path, at twice the field's pace, gives l(u) = V/V0 along it."""
    _, primitive = rest_to_rest
    field = primitive.field
    path = field.rollout(np.array([0.9, -0.4, 0.3]), 0.01, n_steps=400).x
    t = np.linspace(0.0, 2.0, 201)  # every second state of the path: twice as fast
    law = fit_time_law(field, [path[::2]], [t])
    v, _ = lyapunov(field, path[::2])
    knots = np.linspace(0, 1, len(law.level))
    np.testing.assert_allclose(law.level, np.interp(knots, t / 2.0, v / v[0]), atol=0.01)  # Euler at half the step
    assert law.level[0] == 1.0 and np.all(np.diff(law.level) <= 0)
    assert law.duration == pytest.approx(2.0)


def test_monotone_alignment_recovers_a_re_timing():
    from cdsp.learn.time_law import monotone_alignment

    path = np.stack([np.linspace(1.0, 0.0, 500), np.zeros(500)], axis=1)
    chosen = np.unique((499 * np.linspace(0.0, 1.0, 60) ** 3).astype(int))  # slow first, then fast
    matched = monotone_alignment(np.linalg.norm(path[chosen][:, None, :] - path[None, :, :], axis=2))
    np.testing.assert_array_equal(matched, chosen)


def test_save_load_keeps_the_time_law_and_old_files_load_without_it(rest_to_rest, tmp_path):
    motion, primitive = rest_to_rest
    path = tmp_path / "timed.json"
    cdsp.save(primitive, path)
    loaded = cdsp.load(path)
    np.testing.assert_array_equal(loaded.time_law.level, primitive.time_law.level)
    start = motion.demos[0].start_quaternion
    np.testing.assert_array_equal(loaded.rollout(start, 0.01, 100).q, primitive.rollout(start, 0.01, 100).q)
    document = json.loads(path.read_text())
    assert "time_law" in json.dumps(document)
    untimed = OrientationPrimitive.from_dict({k: v for k, v in primitive.to_dict().items() if k != "time_law"})
    assert untimed.time_law is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"level": [0.9, 0.5, 0.0]}, "start at 1"),
        ({"level": [1.0, 0.5, 0.7]}, "not increase"),
        ({"level": [1.0]}, "at least 2"),
        ({"level": [1.0, np.nan]}, "finite"),
        ({"duration": 0.0}, "duration"),
        ({"rho_min": 0.0}, "rho_min"),
        ({"rho_max": 0.5}, "rho_max"),
        ({"rho_max": 1e4}, "rho_max"),
        ({"rho_min": 1e-300}, "rho_min"),
        ({"gain": -1.0}, "gain"),
        ({"coupling": -1.0}, "coupling"),
        ({"coupling": np.inf}, "coupling"),
        ({"coupling_ramp": 0.0}, "ramp"),
        ({"coupling_ramp": 1.5}, "ramp"),
        ({"nominal_starts": [[np.nan, 0.0, 0.0]]}, "nominal starts"),
        ({"nominal_starts": [1.0, 0.0, 0.0]}, "nominal starts"),
        ({"nominal_starts": np.zeros((0, 3))}, "nominal starts"),
    ],
)
def test_bad_time_laws_are_refused(kwargs, match):
    arguments = {"level": [1.0, 0.5, 0.0], "duration": 2.0, **kwargs}
    with pytest.raises(ParameterError, match=match):
        TimeLaw(**arguments)


def test_timing_needs_a_constant_metric(rest_to_rest):
    motion, primitive = rest_to_rest
    demos = list(motion.demos)
    with pytest.raises(ParameterError, match="constant-metric"):
        fit_orientation(demos, n_components=3, method="gmr", timing=True)
    assert fit_orientation(demos, n_components=3, method="gmr").time_law is None  # default: off for gmr
    assert fit_orientation(demos, n_components=3, timing=False).time_law is None
    gmr = fit_orientation(demos, n_components=3, method="gmr")
    with pytest.raises(ParameterError, match="constant metric"):
        OrientationPrimitive(gmr.field, gmr.goal, time_law=primitive.time_law)
    with pytest.raises(ParameterError, match="TimeLaw"):
        OrientationPrimitive(primitive.field, primitive.goal, time_law={"level": [1.0, 0.0]})


@pytest.fixture(scope="module")
def arcs():
    """Three 2-D arcs 30 units apart at their starts, minimum-jerk timing, and a field fitted on them."""
    tau = np.linspace(0.0, 1.0, 200)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    demos = []
    for angle in (0.6, 0.9, 1.2):
        start = 100.0 * np.array([np.cos(angle), np.sin(angle)])
        bend = np.array([-start[1], start[0]]) * 0.3 * np.sin(np.pi * s)[:, None]
        x = (1.0 - s)[:, None] * start + bend
        x[-1] = 0.0
        demos.append(cdsp.Demonstration.from_positions(2.0 * tau, x, goal=np.zeros(2)))
    return demos, cdsp.fit(demos, n_components=3)


def test_a_position_time_law_brings_rest_to_rest_timing_and_keeps_the_certificate(arcs, spiral2d):
    """Positions: arcs at minimum-jerk timing are reproduced much closer in time with the law."""
    demos, field = arcs
    law = fit_time_law(field, [d.x for d in demos], [d.t for d in demos])
    timed = field.with_time_law(law)
    assert field.time_law is None and timed.time_law is law
    err_timed = np.mean([np.mean(np.linalg.norm(timed.rollout(d.x[0], d.mean_dt, d.n_samples - 1).x - d.x, axis=1)) for d in demos])
    err_field = np.mean([np.mean(np.linalg.norm(field.rollout(d.x[0], d.mean_dt, d.n_samples - 1).x - d.x, axis=1)) for d in demos])
    assert err_timed < 0.6 * err_field, (err_timed, err_field)
    run = timed.rollout(np.array([[300.0, -200.0], [-50.0, 400.0]]), 0.01, until_converged=True)
    assert run.converged
    np.testing.assert_array_equal(cdsp.PositionPrimitive.from_dict(timed.to_dict()).time_law.level, law.level)
    assert "time_law" not in field.to_dict()  # files of untimed models are unchanged
    gmr = cdsp.fit(spiral2d, n_components=2, method="gmr")
    with pytest.raises(ParameterError, match="constant metric"):
        gmr.with_time_law(law)


def test_after_a_goal_change_or_a_push_the_law_goes_on_from_the_new_state(rest_to_rest):
    """Neither a goal moved closer nor a push makes the law stall: the state keeps converging."""
    motion, primitive = rest_to_rest
    start, dt = motion.demos[0].start_quaternion, 0.01
    halfway = int(0.5 * primitive.time_law.duration / dt)
    near = quat.multiply(primitive.goal, quat.exp(0.5 * primitive.tangent(start) * 0.3))  # closer than the state
    moved = primitive.rollout(start, dt, halfway + 60, goal_changes={halfway: near})
    remaining = quat.distance(moved.q[halfway:], near)
    assert remaining[-1] < 0.7 * remaining[0], remaining[[0, -1]]
    pushed = primitive.rollout(start, dt, halfway + 60, pushes={halfway: [0.0, 0.0, -0.4]})
    after = quat.distance(pushed.q[halfway:], primitive.goal)
    assert after[-1] < 0.9 * after[0]
    assert pushed.converged is False or pushed.final_angle < after[0]


def test_the_law_ends_when_the_demonstrations_have_arrived(rest_to_rest):
    from cdsp.timing.time_law import LEVEL_END

    _, primitive = rest_to_rest
    law = primitive.time_law
    assert 0.5 < law.end <= 1.0
    knots = np.linspace(0, 1, len(law.level))
    assert np.all(law.level[knots < law.end] > LEVEL_END)
    ones = law.factor(law.end * law.duration, np.array([0.5]), np.array([1.0]), np.array([-1.0]))
    np.testing.assert_array_equal(ones, [1.0])


def test_state_dependent_fields_have_no_time_law_and_say_why(spiral2d):
    sd = cdsp.fit(spiral2d, method="cdsp-sd", n_components=2)
    assert sd.without_time_law() is sd and sd.with_time_law(None) is sd
    law = TimeLaw(np.array([1.0, 0.5, 0.0]), 2.0)
    with pytest.raises(ParameterError, match="constant metric"):
        sd.with_time_law(law)


# --- coupling to the nominal reproduction -----------------------------------------------


@pytest.fixture(scope="module")
def perturbed(rest_to_rest):
    """The mean demonstration and 10 starts turned 0.2-0.5 rad away from its start."""
    from cdsp.bench.orientation import mean_demonstration, perturbed_starts

    motion, _ = rest_to_rest
    t, q = mean_demonstration(list(motion.demos), motion.goal)
    return t, q, perturbed_starts(q[0], 10, np.random.default_rng(5))


def test_coupling_joins_the_demonstrated_motion_from_new_starts(rest_to_rest, perturbed):
    """From perturbed starts the coupled law follows the mean demonstration in time far closer."""
    _, primitive = rest_to_rest
    uncoupled = primitive.with_time_law(primitive.time_law.without_coupling())
    t, q_mean, starts = perturbed
    dt, n = float(t[1]), len(t) - 1

    def error(model):
        run = model.rollout(starts, dt, n, duration=float(t[-1]))
        return np.mean(quat.distance(run.q, q_mean[:, None, :]))

    assert error(primitive) < 0.5 * error(uncoupled), (error(primitive), error(uncoupled))


def test_from_a_demonstration_start_the_coupling_does_not_pull(rest_to_rest):
    """From a demonstration's start the nominal is the field's own reproduction: no pull."""
    motion, primitive = rest_to_rest
    law = primitive.time_law
    start = motion.demos[1].start_quaternion
    coupled = primitive.rollout(start, 0.01, 300)
    uncoupled = primitive.with_time_law(law.without_coupling()).rollout(start, 0.01, 300)
    np.testing.assert_allclose(coupled.q, uncoupled.q, atol=1e-12)
    np.testing.assert_allclose(coupled.angular_velocity, uncoupled.angular_velocity, atol=1e-10)


def test_a_coupled_rollout_leaves_its_start_at_rest_and_ends_on_the_field(rest_to_rest, perturbed):
    _, primitive = rest_to_rest
    uncoupled = primitive.with_time_law(primitive.time_law.without_coupling())
    _, _, starts = perturbed
    coupled_run, field_run = primitive.rollout(starts, 0.01, 600), uncoupled.rollout(starts, 0.01, 600)
    np.testing.assert_allclose(coupled_run.angular_velocity[0], field_run.angular_velocity[0], atol=1e-12)  # no pull at t = 0
    late = coupled_run.t >= primitive.time_law.duration
    field = primitive.angular_velocity(coupled_run.q[late].reshape(-1, 4)).reshape(coupled_run.angular_velocity[late].shape)
    np.testing.assert_allclose(coupled_run.angular_velocity[late], field, atol=1e-12)


def _v_ratio(primitive, run):
    """V along a rollout of each start over V at its start, shape (steps, p)."""
    e = primitive.tangent(run.q.reshape(-1, 4)).reshape(*run.q.shape[:-1], 3)
    v = np.einsum("...i,ij,...j->...", e, primitive.field.metric, e)
    return v / v[:1]


def test_coupling_is_stable_for_coarse_steps(rest_to_rest, perturbed):
    """The pull is taken exactly over each step: even a huge gain on coarse steps never overshoots."""
    import dataclasses

    from cdsp.timing.time_law import COUPLING_BOUND

    _, primitive = rest_to_rest
    _, _, starts = perturbed
    stiff = primitive.with_time_law(dataclasses.replace(primitive.time_law, coupling=1e4))
    run = stiff.rollout(starts, primitive.time_law.duration / 15, until_converged=True, tol=1e-3)
    assert run.converged
    assert np.max(np.abs(np.linalg.norm(run.q, axis=-1) - 1.0)) < 1e-12
    assert np.max(_v_ratio(primitive, run)) <= COUPLING_BOUND * (1 + 1e-9)  # an Euler pull would leave that bound


def test_the_coupling_does_not_drag_starts_near_the_goal_out(rest_to_rest):
    """A start at the goal stays there; a start near it stays within the bound on V."""
    from cdsp.timing.time_law import COUPLING_BOUND

    motion, primitive = rest_to_rest
    at_goal = primitive.rollout(primitive.goal, 0.01, 300)
    assert np.max(quat.distance(at_goal.q, primitive.goal[None, :])) < 1e-12
    near = quat.multiply(primitive.goal, quat.exp(0.5 * 0.05 * primitive.tangent(motion.demos[0].start_quaternion)))
    run = primitive.rollout(near, 0.01, 400)
    assert np.max(_v_ratio(primitive, run)) <= COUPLING_BOUND * (1 + 1e-9)
    speeds = np.linalg.norm(run.angular_velocity, axis=1)
    demo_speed = np.max(quat.distance(motion.demos[0].quaternion[1:], motion.demos[0].quaternion[:-1])) / motion.demos[0].mean_dt
    assert np.max(speeds) < demo_speed  # no swing out along the demonstrated motion


def test_a_goal_change_ends_the_coupling(rest_to_rest, perturbed):
    _, primitive = rest_to_rest
    _, _, starts = perturbed
    at = 50
    goal = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.2]), primitive.goal)
    run = primitive.rollout(starts[0], 0.01, 200, goal_changes={at: goal})
    field = primitive.with_goal(goal).angular_velocity(run.q[at + 1:])
    velocity = run.angular_velocity[at + 1:]
    cosine = np.einsum("ni,ni->n", velocity, field) / (np.linalg.norm(velocity, axis=1) * np.linalg.norm(field, axis=1))
    assert np.all(cosine > 1 - 1e-9)


def test_a_coupled_position_law_joins_a_new_start_to_the_demonstrated_arc(arcs):
    """Positions (2-D): a start off a demonstration's start follows it in time closer when coupled."""
    demos, field = arcs
    law = fit_time_law(field, [d.x for d in demos], [d.t for d in demos])
    coupled, uncoupled = field.with_time_law(law), field.with_time_law(law.without_coupling())
    demo = demos[1]
    starts = demo.x[0] + np.array([[12.0, -8.0], [-10.0, 6.0], [5.0, 12.0]])

    def error(model):
        run = model.rollout(starts, demo.mean_dt, demo.n_samples - 1)
        return np.mean(np.linalg.norm(run.x - demo.x[:, None, :], axis=-1))

    assert error(coupled) < 0.8 * error(uncoupled), (error(coupled), error(uncoupled))
    together = coupled.rollout(starts, demo.mean_dt, 120)
    for i, start in enumerate(starts):
        np.testing.assert_allclose(together.x[:, i], coupled.rollout(start, demo.mean_dt, 120).x, atol=1e-10)
    assert coupled.rollout(np.zeros(2), demo.mean_dt, 100).x.max() == 0.0  # the goal stays put


def test_a_push_ends_the_coupling(rest_to_rest, perturbed):
    """After a push the field and the restarted law take over: the velocity is parallel to the field's."""
    _, primitive = rest_to_rest
    _, _, starts = perturbed
    at = 50
    run = primitive.rollout(starts[0], 0.01, 200, pushes={at: [0.0, 0.3, 0.0]})
    velocity = run.angular_velocity[at:]
    field = primitive.angular_velocity(run.q[at:])
    cosine = np.einsum("ni,ni->n", velocity, field) / (np.linalg.norm(velocity, axis=1) * np.linalg.norm(field, axis=1))
    assert np.all(cosine > 1 - 1e-9)
    before = run.angular_velocity[10:at]
    field_before = primitive.angular_velocity(run.q[10:at])
    cosine_before = np.einsum("ni,ni->n", before, field_before) / (np.linalg.norm(before, axis=1) * np.linalg.norm(field_before, axis=1))
    assert np.min(cosine_before) < 1 - 1e-6  # the coupling acted before the push


def test_coupling_round_trips_and_old_laws_load_uncoupled(rest_to_rest):
    _, primitive = rest_to_rest
    law = primitive.time_law
    again = TimeLaw.from_dict(json.loads(json.dumps(law.to_dict())))
    np.testing.assert_array_equal(again.nominal_starts, law.nominal_starts)
    assert (again.coupling, again.coupling_ramp) == (law.coupling, law.coupling_ramp)
    old = {k: v for k, v in law.to_dict().items() if k not in ("nominal_starts", "coupling", "coupling_ramp")}
    assert not TimeLaw.from_dict(old).coupled
    assert "uncoupled" in repr(law.without_coupling()) and "coupling=" in repr(law)
    uncoupled = law.without_coupling()
    assert uncoupled.without_coupling() is uncoupled


def test_the_nominal_starts_are_the_demonstrations_starts(rest_to_rest):
    motion, primitive = rest_to_rest
    starts = [primitive.tangent(d.start_quaternion) for d in motion.demos]
    np.testing.assert_allclose(primitive.time_law.nominal_starts, starts, atol=1e-12)


def test_the_nominal_of_a_new_start_weights_the_nearer_demonstrations(rest_to_rest):
    """Between two demonstration starts the nominal is a blend, nearer the nearer start."""
    from cdsp.timing.time_law import TimedRun

    _, primitive = rest_to_rest
    law = primitive.time_law
    field = primitive.field
    a, b = law.nominal_starts[0], law.nominal_starts[1]
    z0 = np.stack([a, 0.8 * a + 0.2 * b, b])
    run = TimedRun(law, field.velocity, field.metric, z0, 0.01)
    nominal = run.nominal(0)
    np.testing.assert_allclose(nominal[0], a, atol=1e-12)
    np.testing.assert_allclose(nominal[2], b, atol=1e-12)
    assert np.linalg.norm(nominal[1] - a) < np.linalg.norm(nominal[1] - b)
    later = run.nominal(100)  # the blend of the reproductions, not of the starts only
    assert np.linalg.norm(later[0]) < np.linalg.norm(a) and np.all(np.isfinite(later))
    assert run.nominal(10**6) is None  # after the law's end: no coupling


def test_coupling_can_be_turned_on_again_but_not_without_nominal_starts(rest_to_rest):
    _, primitive = rest_to_rest
    law = primitive.time_law
    again = law.without_coupling().with_coupling(law.coupling)
    assert again.coupled and again.coupling == law.coupling
    with pytest.raises(ParameterError, match="nominal starts"):
        TimeLaw(law.level, law.duration).with_coupling()


def test_nominal_starts_of_the_wrong_dimension_are_refused(rest_to_rest):
    _, primitive = rest_to_rest
    law = TimeLaw(primitive.time_law.level, primitive.time_law.duration, nominal_starts=np.ones((2, 2)))
    with pytest.raises(ParameterError, match="dimension 2, the field 3"):
        primitive.with_time_law(law)


def test_a_model_file_with_tampered_nominal_starts_is_refused(rest_to_rest, tmp_path):
    from cdsp.exceptions import ModelFileError

    _, primitive = rest_to_rest
    path = tmp_path / "timed.json"
    cdsp.save(primitive, path)
    text = path.read_text()
    document = json.loads(text)

    def tamper(node):
        if isinstance(node, dict):
            if "nominal_starts" in node:
                node["nominal_starts"] = [row[:2] for row in node["nominal_starts"]]
                return True
            return any(tamper(v) for v in node.values())
        return False

    assert tamper(document)
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="nominal starts"):
        cdsp.load(path)
