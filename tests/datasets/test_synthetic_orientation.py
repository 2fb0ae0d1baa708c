"""The synthetic orientation motions: fixed by the seed, smooth, ending at their goals."""

import numpy as np

from cdsp.datasets.synthetic_orientation import (
    N_DEMOS,
    N_MOTIONS,
    synthetic_orientation_motions,
)
from cdsp.spaces import quaternion as quat


def test_motions_are_reproducible_and_end_at_their_goal():
    first = synthetic_orientation_motions()
    again = synthetic_orientation_motions()
    assert len(first) == N_MOTIONS
    for a, b in zip(first[:5], again[:5]):
        np.testing.assert_array_equal(a.demos[0].quaternion, b.demos[0].quaternion)
    for motion in first:
        assert len(motion.demos) == N_DEMOS
        for demo in motion.demos:
            assert quat.distance(demo.goal_quaternion, motion.goal) < 1e-12
            assert np.all(np.abs(np.linalg.norm(demo.quaternion, axis=1) - 1) < 1e-12)
            steps = quat.distance(demo.quaternion[1:], demo.quaternion[:-1])
            assert steps.max() < 0.1  # smooth: no jumps between samples


def test_some_motions_swing_away_from_the_goal_first():
    motions = synthetic_orientation_motions()
    flags = [m.non_monotone for m in motions]
    assert 0 < sum(flags) < len(flags)
    for motion in motions:
        angle = quat.distance(motion.demos[0].quaternion, motion.goal[None, :])
        rises = angle.max() > angle[0] + 0.05
        if motion.non_monotone:
            assert rises, motion.name


def test_other_seeds_give_other_motions():
    a = synthetic_orientation_motions(n_motions=2, seed=1)
    b = synthetic_orientation_motions(n_motions=2, seed=2)
    assert not np.allclose(a[0].goal, b[0].goal)
