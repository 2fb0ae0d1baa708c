"""The Q function's compact form against the expansion written out, and its gradient."""

import numpy as np

from cdsp.intent.network import SigmoidNetwork, sigmoid
from cdsp.intent.q_function import (
    TransitionModel,
    expected_transition_cost,
    stack_statistics,
)


def _setup(seed=0, n=6, h=7):
    rng = np.random.default_rng(seed)
    net = SigmoidNetwork(u=rng.normal(size=(n + 4, h)), w=rng.normal(size=(h, n)), n_x=n)
    q = np.diag(rng.uniform(0.05, 0.2, n))
    model = TransitionModel(net, q, 0.1)
    raw = []
    for _ in range(3):
        a = 0.1 * rng.normal(size=(n, n))
        b = 0.1 * rng.normal(size=(n, n))
        xb0, xb1 = rng.normal(size=n), rng.normal(size=n)
        raw.append((xb0, xb1, xb1 + 0.1 * rng.normal(size=n), a @ a.T + 0.01 * np.eye(n),
                    xb0 + 0.1 * rng.normal(size=n), b @ b.T + 0.01 * np.eye(n), 0.05 * rng.normal(size=(n, n))))
    return rng, net, q, model, raw


def _expansion(net, q, ts, raw, g):
    """E[V_t] from seed eqs. (2.4.8)-(2.4.13) in matrix form (mixed term with coefficient 1)."""
    n = net.n_x
    qi = np.linalg.inv(q)
    a_mat = qi + qi.T
    total = 0.0
    for xb0, xb1, xh1, p1, xh0, p0, pc in raw:
        act = net.u.T @ np.concatenate([xb0, g, [1.0]])
        s = sigmoid(act)
        s1, s2 = s * (1 - s), s * (1 - s) * (1 - 2 * s)
        jac = np.eye(n) + ts * net.w.T @ np.diag(s1) @ net.u_x.T
        r = xb1 - (xb0 + ts * net.w.T @ s)
        lam = -a_mat @ r  # dV/df
        v_pp = jac.T @ a_mat @ jac + ts * net.u_x @ np.diag((net.w @ lam) * s2) @ net.u_x.T
        d1, d0 = xh1 - xb1, xh0 - xb0
        total += (r @ qi @ r + (a_mat @ r) @ d1 - (jac.T @ a_mat @ r) @ d0
                  + 0.5 * np.trace(a_mat @ (p1 + np.outer(d1, d1))) + 0.5 * np.trace(v_pp @ (p0 + np.outer(d0, d0)))
                  + np.trace(-a_mat @ jac @ (pc + np.outer(d1, d0)).T))
    return total


def test_compact_q_equals_the_written_out_expansion():
    """The reduced statistics give the same E[V] as the matrix-form Taylor expansion."""
    rng, net, q, model, raw = _setup()
    stats = stack_statistics([model.statistics(*r) for r in raw])
    for _ in range(3):
        g = rng.normal(size=3)
        cost, _ = expected_transition_cost(model, stats, g)
        np.testing.assert_allclose(cost[0], _expansion(net, q, model.ts, raw, g), rtol=1e-10)


def test_q_gradient_matches_finite_differences():
    """The analytic d/dg of the Q function's cost matches central finite differences."""
    rng, net, q, model, raw = _setup(seed=3)
    stats = stack_statistics([model.statistics(*r) for r in raw])
    goals = rng.normal(size=(4, 3))
    _, grad = expected_transition_cost(model, stats, goals, gradient=True)
    eps = 1e-6
    for i in range(3):
        step = np.zeros(3)
        step[i] = eps
        plus, _ = expected_transition_cost(model, stats, goals + step)
        minus, _ = expected_transition_cost(model, stats, goals - step)
        np.testing.assert_allclose(grad[:, i], (plus - minus) / (2 * eps), rtol=1e-5, atol=1e-6)


def test_expansion_is_exact_for_a_quadratic_cost():
    """With U_x = 0 the transition is affine in x, V is quadratic, and the expansion equals a Monte Carlo mean."""
    rng, net, q, _, raw = _setup(seed=5, n=3, h=4)
    u = net.u.copy()
    u[:3] = 0.0
    net = net.with_weights(u=u)
    model = TransitionModel(net, q, 0.1)
    xb0, xb1, xh1, p1, xh0, p0, _ = raw[0]
    joint_cov = np.block([[p1, np.zeros((3, 3))], [np.zeros((3, 3)), p0]])
    samples = rng.multivariate_normal(np.concatenate([xh1, xh0]), joint_cov, size=200_000)
    g = rng.normal(size=3)
    f_off = model.ts * net(np.zeros(3), g)  # f(x) = x + const when U_x = 0
    r = samples[:, :3] - samples[:, 3:] - f_off
    monte_carlo = np.mean(np.einsum("ni,ij,nj->n", r, np.linalg.inv(q), r))
    stats = model.statistics(xb0, xb1, xh1, p1, xh0, p0, np.zeros((3, 3)))
    cost, _ = expected_transition_cost(model, stats, g)
    np.testing.assert_allclose(cost[0], monte_carlo, rtol=1e-2)
