"""Demonstration validation, derived quantities, and the common-goal check."""

import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cdsp.data.demonstration import Demonstration, check_common_goal
from cdsp.exceptions import DemonstrationError


def line(n=5, d=2, start=(1.0, 2.0, 3.0), goal=(0.0, 0.0, 0.0), t0=0.0, dt=0.1):
    """A straight motion from ``start`` to ``goal`` in ``n`` evenly timed samples."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    x = (1.0 - s) * np.array(start[:d]) + s * np.array(goal[:d])
    t = t0 + dt * np.arange(n)
    return t, x, np.gradient(x, t, axis=0)


def raises(match):
    return pytest.raises(DemonstrationError, match=re.escape(match))


def test_valid_demonstration_is_float64_read_only_copy():
    """Arrays are copied to float64 and made read-only; the caller's arrays stay writable."""
    t, x, xdot = line()
    x_int = np.round(x * 10).astype(int)
    demo = Demonstration(t=t, x=x_int, xdot=10 * xdot)
    for array in (demo.t, demo.x, demo.xdot, demo.goal):
        assert array.dtype == np.float64
        assert not array.flags.writeable
    x_int[0, 0] = 99
    assert demo.x[0, 0] == 10.0
    assert t.flags.writeable and demo.t is not t
    with pytest.raises(ValueError):
        demo.x[0, 0] = 1.0


def test_demonstration_is_frozen():
    """Fields cannot be reassigned after construction."""
    demo = Demonstration(*line())
    with pytest.raises(AttributeError):
        demo.x = np.zeros((5, 2))


def test_goal_defaults_to_last_sample():
    """Without a goal, the goal is the last position."""
    t, x, xdot = line(start=(4.0, 5.0, 6.0), goal=(1.0, -1.0, 0.0))
    demo = Demonstration(t=t, x=x, xdot=xdot)
    np.testing.assert_array_equal(demo.goal, [1.0, -1.0])


def test_properties():
    """n_samples, dim, duration, mean_dt and start follow from the arrays."""
    demo = Demonstration(*line(n=11, d=3, t0=2.0, dt=0.5))
    assert demo.n_samples == 11
    assert demo.dim == 3
    assert demo.duration == pytest.approx(5.0)
    assert demo.mean_dt == pytest.approx(0.5)
    np.testing.assert_array_equal(demo.start, [1.0, 2.0, 3.0])


def test_repr_is_short_and_names_the_label():
    """The repr summarises the demonstration instead of printing its arrays."""
    text = repr(Demonstration(*line(n=1000), label="trial 2"))
    assert text.startswith("Demonstration(label='trial 2', n_samples=1000, dim=2")
    assert len(text) < 200


@pytest.mark.parametrize(
    ("x", "message"),
    [
        (np.zeros(5), "expected x of shape (n, d) with d in (2, 3), got (5,)"),
        (np.zeros((5, 4)), "expected x of shape (n, d) with d in (2, 3), got (5, 4)"),
        (np.zeros((5, 1)), "expected x of shape (n, d) with d in (2, 3), got (5, 1)"),
        (np.zeros((5, 2, 1)), "expected x of shape (n, d) with d in (2, 3), got (5, 2, 1)"),
    ],
)
def test_wrong_x_shape(x, message):
    """x must be (n, d) with d in (2, 3)."""
    t, _, xdot = line()
    with raises(message):
        Demonstration(t=t, x=x, xdot=xdot)


def test_wrong_t_shape():
    """t must be (n,) matching x."""
    t, x, xdot = line()
    with raises("expected t of shape (5,) to match x (5, 2), got (4,)"):
        Demonstration(t=t[:4], x=x, xdot=xdot)
    with raises("expected t of shape (5,) to match x (5, 2), got (1, 5)"):
        Demonstration(t=t[None], x=x, xdot=xdot)


def test_wrong_xdot_shape():
    """xdot must have the shape of x."""
    t, x, xdot = line()
    with raises("expected xdot of shape (5, 2) like x, got (5, 3)"):
        Demonstration(t=t, x=x, xdot=np.zeros((5, 3)))


def test_wrong_goal_shape():
    """goal must be (d,)."""
    t, x, xdot = line()
    with raises("expected goal of shape (2,), got (3,)"):
        Demonstration(t=t, x=x, xdot=xdot, goal=np.zeros(3))


def test_non_numeric_input():
    """Non-numeric arrays are refused with the field name."""
    t, x, xdot = line()
    with raises("x must be numeric"):
        Demonstration(t=t, x=[["a", "b"]] * 5, xdot=xdot)


def test_label_must_be_a_string():
    """A label that is not a str is refused."""
    with raises("expected label to be a str, got int"):
        Demonstration(*line(), label=3)


@pytest.mark.parametrize("n", [0, 1])
def test_fewer_than_two_samples(n):
    """A demonstration needs at least 2 samples."""
    t, x, xdot = line()
    with raises(f"expected at least 2 samples, got {n}"):
        Demonstration(t=t[:n], x=x[:n], xdot=xdot[:n])


@pytest.mark.parametrize("field", ["t", "x", "xdot"])
@pytest.mark.parametrize(("bad", "kind"), [(np.nan, "NaN"), (np.inf, "inf"), (-np.inf, "inf")])
def test_non_finite_values_name_field_and_sample(field, bad, kind):
    """NaN or inf is reported with the field, the kind and the first bad sample."""
    arrays_ = dict(zip(("t", "x", "xdot"), line(n=20)))
    array = arrays_[field].copy()
    array[17, ...] = bad
    array[18, ...] = bad
    arrays_[field] = array
    with raises(f"demonstration 3: {field} contains {kind} at sample 17"):
        Demonstration(**arrays_, label="demonstration 3")


def test_positions_too_large_for_any_unit_are_refused():
    """A corrupted 1e300 is named, not mistaken for the motion's extent ("starts at its goal")."""
    t, x, xdot = line(n=20)
    x = x.copy()
    x[5, 0] = -1e300
    with raises("x contains -1e+300 at sample 5, beyond 1e+12 in magnitude"):
        Demonstration(t=t, x=x, xdot=xdot)


def test_an_integer_beyond_any_float_is_a_demonstration_error():
    """A Python int of 10**400 cannot become a float: the error names the field, it is not a bare OverflowError."""
    t, x, _ = line(n=5)
    with raises("x must be numeric: int too large to convert to float"):
        Demonstration.from_positions(t, [[10**400, 0.0]] + x[1:].tolist())


def test_clock_and_velocities_are_not_bounded():
    """Only positions are bounded: a clock may count nanoseconds since 1970, and nanometres sampled every
    nanosecond are 1e15 nm/s."""
    t, x, xdot = line(n=20)
    Demonstration(t=1.7e18 + t * 1e9, x=x, xdot=xdot * 1e-9)
    fine = Demonstration.from_positions(t * 1e-9 / t[-1], (x - x[-1]) * 1e6, label="nm every ns")
    assert np.abs(fine.xdot).max() > 1e12


def test_non_finite_goal():
    """A NaN goal is reported by entry."""
    t, x, xdot = line()
    with raises("goal contains NaN at entry 1"):
        Demonstration(t=t, x=x, xdot=xdot, goal=[0.0, np.nan])


@pytest.mark.parametrize("bad_t", [[0.0, 0.1, 0.1, 0.3, 0.4], [0.0, 0.1, 0.05, 0.3, 0.4]])
def test_time_must_increase_strictly(bad_t):
    """Repeated or decreasing times are refused, naming the first offending pair."""
    _, x, xdot = line()
    with pytest.raises(DemonstrationError, match=r"t must be strictly increasing, got t\[2\]"):
        Demonstration(t=bad_t, x=x, xdot=xdot)


def test_zero_length_motion():
    """A demonstration that never moves is refused."""
    t, _, _ = line()
    with raises("zero-length motion: path length 0 over 5 samples"):
        Demonstration(t=t, x=np.ones((5, 2)), xdot=np.zeros((5, 2)))


def test_motion_that_starts_at_its_goal():
    """A loop that starts where it ends has nothing to converge to."""
    t = np.linspace(0.0, 1.0, 50)
    x = np.stack([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t)], axis=1)
    with raises("the motion starts at its goal"):
        Demonstration(t=t, x=x, xdot=np.zeros_like(x), goal=x[0])


def test_t_may_start_anywhere():
    """t[0] need not be 0."""
    demo = Demonstration(*line(t0=-3.0))
    assert demo.t[0] == -3.0


def test_from_positions_differentiates_and_stops_at_the_end():
    """Velocities are np.gradient in time, with zero velocity at the last sample."""
    t = np.array([0.0, 0.1, 0.3, 0.6])
    x = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 3.0], [4.0, 5.0]])
    demo = Demonstration.from_positions(t, x, label="hand")
    expected = np.gradient(x, t, axis=0)
    expected[-1] = 0.0
    np.testing.assert_allclose(demo.xdot, expected)
    np.testing.assert_array_equal(demo.goal, x[-1])
    assert demo.label == "hand"


@given(
    start=arrays(np.float64, 3, elements=st.floats(-100, 100)),
    velocity=arrays(np.float64, 3, elements=st.floats(-10, 10)).filter(
        lambda v: np.linalg.norm(v) > 1e-3
    ),
    n=st.integers(2, 50),
)
def test_from_positions_recovers_constant_velocity(start, velocity, n):
    """A motion at constant velocity gets that velocity at every sample but the last."""
    t = np.linspace(0.0, 2.0, n) ** 1.5  # uneven steps
    x = start + t[:, None] * velocity
    demo = Demonstration.from_positions(t, x)
    np.testing.assert_allclose(demo.xdot[:-1], np.broadcast_to(velocity, (n - 1, 3)), atol=1e-8)
    np.testing.assert_array_equal(demo.xdot[-1], 0.0)


def test_from_positions_validates_before_differentiating():
    """from_positions reports bad time with the same message as the constructor."""
    with raises("hand: expected t of shape (3,) to match x (3, 2), got (2,)"):
        Demonstration.from_positions([0.0, 1.0], np.zeros((3, 2)), label="hand")


def shifted(demo, offset):
    """``demo`` translated by ``offset`` (positions and goal)."""
    return Demonstration(t=demo.t, x=demo.x + offset, xdot=demo.xdot, goal=demo.goal + offset)


def test_common_goal_returns_same_demos():
    """Demonstrations sharing a goal come back unchanged, in a new list."""
    demos = [
        Demonstration(*line(start=(1.0, 2.0, 0.0))),
        Demonstration(*line(start=(3.0, -1.0, 0.0))),
    ]
    result = check_common_goal(demos)
    assert result == demos and result is not demos
    assert all(a is b for a, b in zip(result, demos))


def test_goal_mismatch_names_spread_demo_and_remedy():
    """A goal spread above tol raises, naming the spread, the worst demo and align=True."""
    base = Demonstration(*line(n=10, start=(100.0, 50.0, 0.0)))
    demos = [base, base, base, shifted(base, np.array([8.4, 0.0]))]
    with pytest.raises(DemonstrationError) as info:
        check_common_goal(demos, tol=1e-3)
    message = str(info.value)
    assert message.startswith("demonstrations end at different goals: spread 6.3 > tol 0.001")
    assert "demonstration 3 ends at [8.4, 0]" in message
    assert message.endswith("pass align=True to translate them onto the mean goal")
    assert info.value.index == 3


def test_goal_mismatch_names_the_label():
    """The worst demonstration's label is part of the message."""
    base = Demonstration(*line())
    other = Demonstration(base.t, base.x + 1.0, base.xdot, label="trial B")
    with raises("demonstration 2 (trial B) ends at [1, 1]"):
        check_common_goal([base, base, other])


def test_default_tolerance_scales_with_the_data():
    """The default tol is 1e-6 of the largest distance of a sample from its goal."""
    base = Demonstration(*line(start=(1000.0, 0.0, 0.0)))  # scale 1000, tol 1e-3
    within = shifted(base, np.array([1.8e-3, 0.0]))  # spread 0.9e-3 from the mean
    beyond = shifted(base, np.array([2.2e-3, 0.0]))  # spread 1.1e-3
    check_common_goal([base, within])
    with raises("spread 0.0011 > tol 0.001"):
        check_common_goal([base, beyond])


def test_align_translates_onto_the_mean_goal():
    """With align=True every demonstration is translated so its goal is the mean goal."""
    base = Demonstration(*line(n=10, start=(10.0, 5.0, 0.0)), label="a")
    other = shifted(base, np.array([2.0, -4.0]))
    aligned = check_common_goal([base, other], align=True, max_goal_spread=float("inf"))
    mean_goal = np.array([1.0, -2.0])
    for before, after in zip([base, other], aligned):
        np.testing.assert_allclose(after.goal, mean_goal)
        np.testing.assert_allclose(after.x - after.goal, before.x - before.goal)
        np.testing.assert_array_equal(after.xdot, before.xdot)
        np.testing.assert_array_equal(after.t, before.t)
        assert after.label == before.label
        assert not after.x.flags.writeable
    np.testing.assert_allclose(base.goal, [0.0, 0.0])  # the input is untouched


def test_common_goal_requires_one_dimension():
    """Demonstrations of different dimensions are refused, naming the odd one."""
    with pytest.raises(DemonstrationError, match="demonstration 1: expected dimension 2") as info:
        check_common_goal([Demonstration(*line(d=2)), Demonstration(*line(d=3))])
    assert info.value.index == 1


def test_common_goal_requires_demonstrations():
    """An empty list, or an element that is not a Demonstration, is refused."""
    with raises("expected at least one demonstration, got none"):
        check_common_goal([])
    with raises("demonstration 1: expected a Demonstration, got ndarray"):
        check_common_goal([Demonstration(*line()), np.zeros((5, 2))])


@pytest.mark.parametrize("tol", [-1.0, np.nan, np.inf])
def test_common_goal_refuses_bad_tolerance(tol):
    """tol must be finite and non-negative."""
    with raises("expected a finite tol >= 0"):
        check_common_goal([Demonstration(*line())], tol=tol)


# --- alignment: one rule, shared with the readers and cdsp fit --align-goals -------------------


def test_align_refuses_a_spread_above_ten_percent_of_the_motion_naming_the_option():
    """Goals 20 % of the motion's size apart are not aligned by default (the old check_common_goal
    aligned any spread silently); max_goal_spread raises the limit, inf accepts any."""
    base = Demonstration(*line(n=10, start=(10.0, 5.0, 0.0)), label="a")
    other = shifted(base, np.array([2.0, -4.0]))  # spread 2.24 of size 11.2: 20 %
    with pytest.raises(DemonstrationError) as info:
        check_common_goal([base, other], align=True)
    message = str(info.value)
    assert "goal spread 2.24 (20 % of the motion's size 11.2) is above the alignment limit 1.12" in message
    assert "Raise max_goal_spread (cdsp fit --max-goal-spread; inf for any)" in message
    assert info.value.index == 0
    assert len(check_common_goal([base, other], align=True, max_goal_spread=2.5)) == 2
    with raises("goal spread 2.24 (20 % of the motion's size 11.2) is above the alignment limit 2 (max_goal_spread)"):
        check_common_goal([base, other], align=True, max_goal_spread=2.0)
    near = shifted(base, np.array([0.5, 0.0]))  # 2 %: aligned by default
    assert np.allclose(check_common_goal([base, near], align=True)[1].goal, [0.25, 0.0])


@pytest.mark.parametrize("bad", [-1.0, np.nan, "far"])
def test_max_goal_spread_must_be_a_non_negative_number(bad):
    from cdsp.exceptions import ParameterError

    base = Demonstration(*line())
    with pytest.raises(ParameterError, match="max_goal_spread must be a number >= 0"):
        check_common_goal([base, shifted(base, np.array([0.1, 0.0]))], align=True, max_goal_spread=bad)


def test_goal_spread_measures_before_alignment():
    """goal_spread gives the spread, the motion's size and the worst demonstration."""
    from cdsp.data.demonstration import goal_spread

    base = Demonstration(*line(n=10, start=(10.0, 5.0, 0.0)))
    spread, scale, worst = goal_spread([base, base, shifted(base, np.array([3.0, 0.0]))])
    assert spread == pytest.approx(2.0) and scale == pytest.approx(np.hypot(10.0, 5.0)) and worst == 2


# --- velocities must be the positions' -------------------------------------------------------


def test_zero_velocities_of_a_moving_demonstration_are_refused_unless_opted_in():
    """Velocities that are all zero while the positions move (the old constructor accepted them, and a
    'certified' model of nothing was learned) are a DemonstrationError naming the opt-in."""
    t, x, _ = line(n=50)
    with pytest.raises(DemonstrationError) as info:
        Demonstration(t=t, x=x, xdot=np.zeros_like(x), label="still")
    message = str(info.value)
    assert message.startswith("still: the velocities do not match the positions: integrated in time they miss")
    assert "(at most 25 % accepted)" in message and "check_velocities=False" in message
    demo = Demonstration(t=t, x=x, xdot=np.zeros_like(x), check_velocities=False)
    assert not demo.xdot.any()


@pytest.mark.parametrize(("factor", "accepted"), [(1.0, True), (1.15, True), (0.0, False), (-1.0, False),
                                                  (1e3, False), (1e-3, False), (2.0, False)])  # fmt: skip
def test_velocities_in_another_unit_or_sign_are_refused(factor, accepted):
    """Scaled velocities (another unit: mm/s against m; a sign flip) miss the path by far more than
    25 %; a gain error of 15 % is within it."""
    t = np.linspace(0.0, 2.0, 200)
    x = np.column_stack([np.cos(t), np.sin(2 * t)])
    xdot = factor * np.column_stack([-np.sin(t), 2 * np.cos(2 * t)])
    if accepted:
        Demonstration(t=t, x=x, xdot=xdot)
    else:
        with raises("the velocities do not match the positions"):
            Demonstration(t=t, x=x, xdot=xdot)


def test_noisy_but_consistent_velocities_are_accepted():
    """Velocity noise of the size of the motion's speed, per sample, integrates out: accepted."""
    from cdsp.data.demonstration import VELOCITY_RTOL, velocity_mismatch

    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 4.0, 1000)
    x = np.column_stack([np.sin(t), 1 - np.cos(t)]) + 1e-3 * rng.standard_normal((1000, 2))
    xdot = np.column_stack([np.cos(t), np.sin(t)]) + rng.standard_normal((1000, 2))
    mismatch, _ = velocity_mismatch(t, x, xdot)
    assert mismatch < 0.5 * VELOCITY_RTOL
    Demonstration(t=t, x=x, xdot=xdot)


def test_the_arrival_at_rest_is_not_a_mismatch():
    """The last velocity is the arrival (zero by convention): a short demonstration whose last step
    is fast still passes."""
    t, x, xdot = line(n=3)
    xdot[-1] = 0.0
    Demonstration(t=t, x=x, xdot=xdot)


def test_check_velocities_must_be_a_bool():
    t, x, xdot = line()
    with raises("expected check_velocities to be a bool, got str"):
        Demonstration(t=t, x=x, xdot=xdot, check_velocities="no")
