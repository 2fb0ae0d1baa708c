"""The g-dependent part of the E-M auxiliary function Q(g, g_hat) of ANIE (seed eq. 2.4.14).

With ``V_t = r^T Q^{-1} r``, ``r = x_t - f(x_{t-1}, g)``, ``f(x, g) = x + Ts W^T sigma(U^T s)``,
the transition term ``E[V_t | Z, g_hat]`` is approximated by the second-order Taylor
expansion of ``V_t`` about the linearisation points ``xbar_t, xbar_{t-1}`` (the measurements
mapped back to the state, seed eq. 2.4.8), whose expectation needs only the E-step's means
and covariances::

    E[V_t] ~ V + dV/dx_t . d_t + dV/dx_{t-1} . d_{t-1}
             + 1/2 tr(V_tt M_t) + 1/2 tr(V_pp M_{t-1}) + tr(V_tp C_t^T)

with ``d = x_hat - xbar``, ``M_t = P_t + d_t d_t^T``, ``M_{t-1} = P_{t-1} + d_{t-1} d_{t-1}^T``,
``C_t = P_{t,t-1} + d_t d_{t-1}^T``, and the derivatives of seed eqs. (2.4.9)-(2.4.13); the
Hessian ``V_pp`` includes the network's second derivative (2.4.13). ``q_t = -E[V_t] / 2``.

Deviation from the printed seed, on purpose: eq. (2.4.8) prints the mixed term with a factor
1/2 (hence 1/4 in 2.4.14). The second-order expansion of a function of (x_t, x_{t-1}) has the
mixed block twice, i.e. coefficient 1; with it the expansion is exact when V is quadratic,
which is what the tests check. The terms that do not depend on g (the initial state and the
measurement terms of 2.4.14) are left out: they shift Q by a constant and move no argmax.

All of it depends on g only through ``a = U^T s`` (the hidden pre-activations): each step is
reduced once to a few vectors and one (h, h) matrix (:class:`StepStatistics`), after which
Q and its gradient in g cost O(h^2) per step and candidate (vectorised over both). The
gradient is analytic (the seed's appendix C is not in the seed text; derived here) and is
checked against finite differences in the tests.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp.intent.network import SigmoidNetwork, sigmoid


@dataclasses.dataclass(frozen=True)
class StepStatistics:
    """One time step of Q, reduced to what its dependence on g needs (h hidden units).

    Attributes:
        a0: U_x^T xbar_{t-1} + u_bias, shape (h,).
        const: the terms of E[V_t] that do not depend on g (scalar).
        w_qi_d: W Q^{-1} (xbar_t - xbar_{t-1}), shape (h,).
        w_a_d: W A (xbar_t - xbar_{t-1}) with A = Q^{-1} + Q^{-T}, shape (h,).
        w_a_dt: W A d_t, shape (h,).
        w_a_dp: W A d_{t-1}, shape (h,).
        e: U_x^T d_{t-1}, shape (h,).
        m1: diag(U_x^T M_{t-1} A W^T), shape (h,).
        m2: diag(U_x^T C_t^T A W^T), shape (h,).
        gn: (W A W^T) * (U_x^T M_{t-1} U_x) elementwise, shape (h, h).
        n_diag: diag(U_x^T M_{t-1} U_x), shape (h,).
    """

    a0: np.ndarray
    const: float
    w_qi_d: np.ndarray
    w_a_d: np.ndarray
    w_a_dt: np.ndarray
    w_a_dp: np.ndarray
    e: np.ndarray
    m1: np.ndarray
    m2: np.ndarray
    gn: np.ndarray
    n_diag: np.ndarray


class TransitionModel:
    """The discretised network model ``f(x, g) = x + Ts W^T sigma(U^T [x; g; 1])`` and its noise.

    Precomputes the products of the weights and ``Q^{-1}`` that every Q evaluation uses.

    Args:
        network: the motion model (outputs xdot, same size as the state).
        process_noise: Q, shape (n, n) (discrete-time, the seed's ``Ts^2 Qc``).
        ts: sampling period [s].
    """

    def __init__(self, network: SigmoidNetwork, process_noise: np.ndarray, ts: float) -> None:
        self.network = network
        self.ts = float(ts)
        self.q = np.asarray(process_noise, dtype=np.float64)
        self.q_inv = np.linalg.inv(self.q)
        self.a = self.q_inv + self.q_inv.T
        w = network.w
        self.g1 = w @ self.q_inv @ w.T  # W Q^-1 W^T
        self.g = w @ self.a @ w.T  # W A W^T
        self.a_wt = self.a @ w.T  # A W^T, (n, h)

    def __call__(self, x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``f(x, g)`` and ``df/dx`` at one state (the EKF's transition)."""
        y, dy = self.network.state_jacobian(x, g)
        return x + self.ts * y, np.eye(x.shape[0]) + self.ts * dy

    def statistics(
        self,
        xbar_prev: np.ndarray,
        xbar: np.ndarray,
        x_hat: np.ndarray,
        p: np.ndarray,
        x_hat_prev: np.ndarray,
        p_prev: np.ndarray,
        p_cross: np.ndarray,
    ) -> StepStatistics:
        """Reduce one step of the expansion to :class:`StepStatistics`.

        Args:
            xbar_prev, xbar: linearisation points xbar_{t-1}, xbar_t, shape (n,).
            x_hat, p: E-step mean and covariance of x_t, shapes (n,), (n, n).
            x_hat_prev, p_prev: E-step mean and covariance of x_{t-1}.
            p_cross: Cov(x_t, x_{t-1}), shape (n, n).
        """
        net = self.network
        u_x, w, a = net.u_x, net.w, self.a
        d = xbar - xbar_prev
        dt = x_hat - xbar
        dp = x_hat_prev - xbar_prev
        m_t = p + np.outer(dt, dt)
        m_p = p_prev + np.outer(dp, dp)
        c_t = p_cross + np.outer(dt, dp)
        ux_m = u_x.T @ m_p  # (h, n)
        n_mat = ux_m @ u_x
        const = (d @ self.q_inv @ d + d @ a @ dt - d @ a @ dp
                 + 0.5 * np.sum(a * m_t) + 0.5 * np.sum(a * m_p) - np.sum(a * c_t))
        return StepStatistics(
            a0=xbar_prev @ u_x + net.u_bias,
            const=float(const),
            w_qi_d=w @ (self.q_inv @ d),
            w_a_d=w @ (a @ d),
            w_a_dt=w @ (a @ dt),
            w_a_dp=w @ (a @ dp),
            e=dp @ u_x,
            m1=np.einsum("jn,nj->j", ux_m, self.a_wt),
            m2=np.einsum("jn,nj->j", u_x.T @ c_t.T, self.a_wt),
            gn=self.g * n_mat,
            n_diag=np.diag(n_mat).copy(),
        )


def stack_statistics(steps: list[StepStatistics]) -> StepStatistics:
    """Stack steps along a leading time axis (for evaluating Q over a whole history)."""
    fields = {f.name: np.stack([getattr(s, f.name) for s in steps]) for f in dataclasses.fields(StepStatistics)}
    return StepStatistics(**fields)


def expected_transition_cost(
    model: TransitionModel, stats: StepStatistics, goals: np.ndarray, *, gradient: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """``E[V_t]`` summed over the steps in ``stats``, for each goal (and its gradient in g).

    Args:
        model: the transition model whose weights produced ``stats``.
        stats: one step (fields without a time axis) or stacked steps (leading axis T).
        goals: shape (k, 3) (or (3,)).
        gradient: also return d/dg.

    Returns:
        ``(cost, grad)``: shapes (k,) and (k, 3) (grad None unless asked).
        The Q function's transition part is ``-cost / 2``.
    """
    goals = np.atleast_2d(goals)
    h_ts = model.ts
    u_g = model.network.u_g  # (3, h)
    g_mat = model.g
    stacked = stats.a0.ndim == 2
    a0 = stats.a0 if stacked else stats.a0[None]
    vec = {name: (getattr(stats, name) if stacked else getattr(stats, name)[None])
           for name in ("w_qi_d", "w_a_d", "w_a_dt", "w_a_dp", "e", "m1", "m2", "n_diag")}
    gn = stats.gn if stacked else stats.gn[None]
    const = np.sum(stats.const)
    act = a0[None, :, :] + (goals @ u_g)[:, None, :]  # (k, T, h)
    s = sigmoid(act)
    s1 = s * (1.0 - s)
    s2 = s1 * (1.0 - 2.0 * s)
    gs = s @ g_mat  # (k, T, h): G s (G symmetric)
    s1e = s1 * vec["e"]
    g_s1e = s1e @ g_mat
    gn_s1 = np.einsum("tij,ktj->kti", gn, s1)
    w_a_r = vec["w_a_d"] - h_ts * gs  # W A r
    s2n = s2 * vec["n_diag"]
    value = (
        -2.0 * h_ts * s * vec["w_qi_d"]
        + h_ts**2 * s * (s @ model.g1)
        - h_ts * s * vec["w_a_dt"]
        + h_ts * s * vec["w_a_dp"]
        - h_ts * vec["w_a_d"] * s1e
        + h_ts**2 * s * g_s1e
        + h_ts * s1 * vec["m1"]
        + 0.5 * h_ts**2 * s1 * gn_s1
        - 0.5 * h_ts * w_a_r * s2n
        - h_ts * s1 * vec["m2"]
    )
    cost = const + value.sum(axis=(1, 2))
    if not gradient:
        return cost, None
    s3 = s1 * (1.0 - 6.0 * s + 6.0 * s * s)
    d_act = (
        s1 * (-2.0 * h_ts * vec["w_qi_d"] + 2.0 * h_ts**2 * (s @ model.g1) - h_ts * vec["w_a_dt"] + h_ts * vec["w_a_dp"])
        - h_ts * vec["w_a_d"] * vec["e"] * s2
        + h_ts**2 * (g_s1e * s1 + gs * vec["e"] * s2)
        + h_ts * vec["m1"] * s2
        + h_ts**2 * gn_s1 * s2
        - 0.5 * h_ts * w_a_r * vec["n_diag"] * s3
        + 0.5 * h_ts**2 * (s2n @ g_mat) * s1
        - h_ts * vec["m2"] * s2
    )
    grad = d_act.sum(axis=1) @ u_g.T  # (k, 3)
    return cost, grad
