"""Tests of cdsp.primitives.position: the position primitive's field, rollouts, pushes, goal changes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.primitives.position import PositionPrimitive


def random_contracting_primitive(rng: np.random.Generator, dim: int, k: int, gamma: float = 1.0) -> PositionPrimitive:
    """A random cdsp-form primitive that satisfies its LMIs by construction.

    With M SPD, W skew and P >= gamma M / 2 + I, A = M^{-1} (W - P) gives
    A^T M + M A = -2 P, hence A^T M + M A + gamma M <= -2 I.
    """
    q = rng.normal(size=(dim, dim))
    metric = q @ q.T + 0.5 * np.eye(dim)
    a = []
    for _ in range(k):
        w = rng.normal(size=(dim, dim))
        w = 3.0 * (w - w.T)
        r = rng.normal(size=(dim, dim))
        p = r @ r.T + gamma * metric / 2 + np.eye(dim)
        a.append(np.linalg.solve(metric, w - p))
    means = rng.uniform(-1, 1, size=(k, dim))
    covs = np.array([np.eye(dim) * rng.uniform(0.05, 0.5) for _ in range(k)])
    priors = rng.dirichlet(np.ones(k))
    return PositionPrimitive(
        goal=rng.uniform(-5, 5, size=dim), length_scale=2.0, time_scale=1.0,
        mixture=GaussianMixture(priors, means, covs), a=np.array(a), metric=metric, gamma=gamma,
    )


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dim=st.sampled_from([2, 3]), k=st.integers(1, 5))
def test_random_contracting_models_converge_from_random_starts(seed, dim, k):
    """Property: a model satisfying its LMIs brings any start to the goal, with M-distance decaying."""
    rng = np.random.default_rng(seed)
    p = random_contracting_primitive(rng, dim, k)
    assert p.certified_margin < 0
    starts = p.goal + rng.uniform(-20, 20, size=(10, dim))
    scale = max(np.abs(np.linalg.eigvals(p.a[i])).max() for i in range(k)) * p.length_scale / p.time_scale
    dt = min(0.01, 0.2 / scale)  # explicit Euler must resolve the fastest mode
    r = p.rollout(starts, dt=dt, until_converged=True, tol=1e-6, max_steps=200_000)
    assert r.converged, r.final_distance
    # |x - x*|_M never grows (up to Euler error).
    e = r.x - r.goal[:, None, :]
    v = np.einsum("tpi,ij,tpj->tp", e, p.metric, e)
    assert np.all(np.diff(v, axis=0) <= 1e-9 * v[:-1] + 1e-12)


def test_velocity_shapes_and_goal():
    """velocity() accepts one state or many and vanishes at the goal."""
    p = random_contracting_primitive(np.random.default_rng(0), 2, 3)
    assert p.velocity(np.zeros(2)).shape == (2,)
    assert p.velocity(np.zeros((7, 2))).shape == (7, 2)
    np.testing.assert_allclose(p.velocity(p.goal), 0.0, atol=1e-12)
    many = np.random.default_rng(1).normal(size=(5, 2))
    np.testing.assert_allclose(p.velocity(many)[2], p.velocity(many[2]))


def test_rollout_with_push_and_goal_change():
    """A push and a goal change mid-rollout need no re-planning: the state ends at the new goal."""
    p = random_contracting_primitive(np.random.default_rng(2), 2, 4)
    new_goal = p.goal + np.array([3.0, -2.0])
    r = p.rollout(p.goal + 10.0, dt=0.002, n_steps=20_000, pushes={500: [4.0, 4.0]},
                  goal_changes={1000: new_goal}, tol=1e-6)
    assert r.converged
    np.testing.assert_allclose(r.x[-1], new_goal, atol=1e-6)
    np.testing.assert_allclose(r.goal[-1], new_goal)
    jump = np.linalg.norm(r.x[500] - r.x[499])
    assert jump > 5.0  # the push is visible in the trajectory


def test_until_converged_stops_early():
    """until_converged ends the rollout once within tol of the goal."""
    p = random_contracting_primitive(np.random.default_rng(3), 3, 2)
    r = p.rollout(p.goal + 1.0, dt=0.001, until_converged=True, tol=1e-3)
    assert r.converged and len(r.t) < 200_000
    assert np.linalg.norm(r.x[-1] - p.goal) <= 1e-3


def test_with_goal_translates_the_field():
    """with_goal gives f_new(x) = f(x - new + old) and keeps the certificate."""
    p = random_contracting_primitive(np.random.default_rng(4), 2, 3)
    q = p.with_goal(p.goal + [1.0, 2.0])
    x = np.array([0.3, -0.7])
    np.testing.assert_allclose(q.velocity(x + [1.0, 2.0]), p.velocity(x))
    assert q.certified_margin == pytest.approx(p.certified_margin)


def test_stored_arrays_are_read_only():
    """The model's arrays cannot be modified in place."""
    p = random_contracting_primitive(np.random.default_rng(5), 2, 2)
    with pytest.raises(ValueError):
        p.a[0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        p.goal[0] = 1.0


@pytest.mark.parametrize(
    "call",
    [
        lambda p: p.velocity(np.zeros(3)),
        lambda p: p.velocity([np.nan, 0.0]),
        lambda p: p.rollout(np.zeros(2), dt=-1.0, n_steps=3),
        lambda p: p.rollout(np.zeros(2), dt=0.1),
        lambda p: p.rollout(np.zeros(2), dt=0.1, n_steps=3, pushes={1: [1.0]}),
        lambda p: p.with_goal([1.0]),
    ],
)
def test_bad_inputs_are_refused(call):
    """Wrong shapes, NaN, non-positive dt, missing length and bad events raise ValueError."""
    p = random_contracting_primitive(np.random.default_rng(6), 2, 2)
    with pytest.raises(ValueError):
        call(p)


def test_dict_round_trip_and_tampered_certificate():
    """to_dict/from_dict round-trips; a stored model whose LMIs fail is refused on load."""
    from cdsp.exceptions import CertificateError

    p = random_contracting_primitive(np.random.default_rng(7), 2, 2)
    q = PositionPrimitive.from_dict(p.to_dict())
    x = np.random.default_rng(8).normal(size=(4, 2))
    np.testing.assert_array_equal(q.velocity(x), p.velocity(x))
    data = p.to_dict()
    data["a"][0] = (-np.asarray(data["a"][0])).tolist()
    with pytest.raises(CertificateError):
        PositionPrimitive.from_dict(data)


def test_lmi_eigenvalue_matches_independent_check():
    """lmi_max_eig agrees with cdsp.certificates.contraction."""
    p = random_contracting_primitive(np.random.default_rng(9), 3, 3)
    assert p.certified_margin == pytest.approx(lmi_max_eigenvalue(p.a, p.metric, p.gamma))
