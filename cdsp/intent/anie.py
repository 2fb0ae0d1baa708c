"""ANIE: the adaptive-neural-intention estimator (seed chapter 2, Algorithm 2.1).

Every frame:

1. E-step: one EKF step of ``x_t = f(x_{t-1}, g_hat_{t-1}) + w`` (the network model,
   Euler-discretised) with the measurement ``z_t = H x_t + v``, giving ``x_t|t``, ``P_t|t``
   and the lag-one joint of ``(x_{t-1}, x_t)`` (:mod:`cdsp.intent.ekf`).
2. M-step: maximise ``Q(g, g_hat)`` (:mod:`cdsp.intent.q_function`), whose terms are
   accumulated over the frames seen so far (the seed's "iterative form"), either
   - ``"direct"``: over the finite set of candidate goals (eq. 2.4.17), or
   - ``"gradem"``: a few Newton iterations over g in R^3 (GradEM, eq. 2.4.16) with the
     analytic gradient and a Hessian by central differences of it, from the previous estimate.
3. Online model update (optional): the RISE identifier's weight laws
   (:mod:`cdsp.intent.rise`) adapt the network to the person, with g_hat from the M-step.

Seed defaults: P0 = 0.2 I, Q = 0.1 I, Sigma_z = 0.2 I, Ts = 1/30 s; the state is initialised
to the first measurement mapped to the state (``x0 = H^T z_0``, H orthogonal).

Choices where the seed is silent: each frame's Q term is evaluated once, with the weights
and the E-step estimates of its own frame (online learning changes the weights later; the old
terms are not re-evaluated) for ``"direct"``; ``"gradem"`` keeps every frame's reduced terms
and re-evaluates the sum at each Newton iterate (cost grows with the frames seen). Newton
steps are taken on the cost ``-2 Q`` with its Hessian made positive definite (eigenvalues
floored) and the step clipped to ``max_step`` metres, so a non-concave Q never sends g away.

Measured on the synthetic reaches (see ``cdsp bench intent``): with the E-step run under the
previous estimate, the expansion's first-order and trace terms reward whichever goal the
filter already assumes (the filtered states lean towards that goal's predictions), and the
online estimate tends to lock onto its first choice. ``q_terms="point"`` keeps only the
zeroth-order term of the expansion, the transition cost at the linearisation points (the
measurements), which has no such feedback. Both are offered and both are benchmarked.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.intent.ekf import ExtendedKalmanFilter
from cdsp.intent.network import SigmoidNetwork
from cdsp.intent.q_function import StepStatistics, TransitionModel, expected_transition_cost, stack_statistics
from cdsp.intent.rise import RiseGains, RiseIdentifier

M_STEPS = ("direct", "gradem")
#: Which terms of the Q expansion enter the M-step: all of eq. (2.4.14), or only the
#: transition cost at the linearisation points (E-step moments replaced by the measurements).
Q_TERMS = ("full", "point")


def check_goals(goals, dim: int = 3) -> np.ndarray:
    """Candidate goals as a finite float64 array of shape (k, dim), k >= 1."""
    goals = np.asarray(goals, dtype=np.float64)
    if goals.ndim == 1 and goals.size == dim:
        goals = goals[None]
    if goals.ndim != 2 or goals.shape[1] != dim:
        raise ParameterError(f"expected candidate goals of shape (k, {dim}), got {goals.shape}")
    if goals.shape[0] == 0:
        raise ParameterError("expected at least one candidate goal, got none")
    if not np.all(np.isfinite(goals)):
        raise ParameterError("candidate goals contain NaN or inf")
    return goals


def check_measurements(z, m: int) -> np.ndarray:
    """Measurements as a finite float64 array of shape (T, m), T >= 1, naming the first bad frame."""
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or z.shape[1] != m or len(z) == 0:
        raise ParameterError(f"expected measurements of shape (T, {m}) with T >= 1, got {z.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(z), axis=1))
    if bad.size:
        raise ParameterError(f"measurements contain NaN or inf at frame {int(bad[0])}")
    return z


@dataclasses.dataclass(frozen=True)
class AnieResult:
    """Per-frame output of :meth:`Anie.infer`.

    Attributes:
        indices: nearest candidate to the estimate at each frame, shape (T,).
        goals: the intention estimate g_hat at each frame, shape (T, 3) [m].
        costs: accumulated ``-2 Q`` (transition part) per candidate, shape (T, k)
            (``"direct"`` only; NaN for ``"gradem"``).
        states: EKF state estimates, shape (T, n).
        frame_seconds: compute time of each frame's update, shape (T,) [s].
    """

    indices: np.ndarray
    goals: np.ndarray
    costs: np.ndarray
    states: np.ndarray
    frame_seconds: np.ndarray


class Anie:
    """The ANIE estimator for one observed person.

    Args:
        network: the offline-trained motion model (state of size n, goal of size 3).
        measurement_matrix: H, shape (m, n).
        ts: sampling period [s].
        p0: initial state covariance, a scalar (times I) or an (n, n) matrix.
        process_noise: Q (discrete), a scalar (times I) or an (n, n) matrix.
        measurement_noise: Sigma_z, a scalar (times I) or an (m, m) matrix.
        m_step: ``"direct"`` or ``"gradem"``.
        newton_iterations: GradEM iterations per frame (seed: 5).
        max_step: GradEM step limit [m].
        online: RISE gains to adapt the network online, or None for the offline model.
        q_terms: ``"full"`` (eq. 2.4.14 with the E-step's means, covariances and
            cross-covariance) or ``"point"`` (only ``V_t(xbar_t, xbar_{t-1}, g)``, the
            expansion's zeroth-order term). See the module docstring for why both exist.
    """

    def __init__(
        self,
        network: SigmoidNetwork,
        measurement_matrix,
        *,
        ts: float = 1.0 / 30.0,
        p0=0.2,
        process_noise=0.1,
        measurement_noise=0.2,
        m_step: str = "direct",
        newton_iterations: int = 5,
        max_step: float = 0.1,
        online: RiseGains | None = None,
        q_terms: str = "full",
    ) -> None:
        if q_terms not in Q_TERMS:
            raise ParameterError(f"q_terms must be one of {Q_TERMS}, got {q_terms!r}")
        self.q_terms = q_terms
        if m_step not in M_STEPS:
            raise ParameterError(f"m_step must be one of {M_STEPS}, got {m_step!r}")
        h = np.asarray(measurement_matrix, dtype=np.float64)
        n = network.n_x
        if h.ndim != 2 or h.shape[1] != n:
            raise ParameterError(f"expected a measurement matrix of shape (m, {n}) for the network's state, got {h.shape}")
        if network.n_out != n:
            raise ParameterError(f"the network must output the state derivative ({n}), got {network.n_out} outputs")
        self.h = h
        self.h_pinv = np.linalg.pinv(h)  # xbar = H^+ z: the measurement inverted, noise ignored
        self.ts = float(ts)
        self.p0 = self._matrix("p0", p0, n)
        self.q = self._matrix("process_noise", process_noise, n)
        self.r = self._matrix("measurement_noise", measurement_noise, h.shape[0])
        self.m_step = m_step
        self.newton_iterations = int(newton_iterations)
        self.max_step = float(max_step)
        self.offline_network = network
        self.online = online
        self.identifier = RiseIdentifier(network, self.ts, online) if online is not None else None
        self._model = TransitionModel(network, self.q, self.ts)

    @staticmethod
    def _matrix(name: str, value, n: int) -> np.ndarray:
        value = np.asarray(value, dtype=np.float64)
        if value.ndim == 0:
            value = float(value) * np.eye(n)
        if value.shape != (n, n) or not np.all(np.isfinite(value)):
            raise ParameterError(f"{name} must be a scalar or a finite ({n}, {n}) matrix, got shape {value.shape}")
        return value

    @property
    def network(self) -> SigmoidNetwork:
        """The model in use (adapted when online learning is on)."""
        return self._model.network

    def reset_adaptation(self) -> None:
        """Forget what online learning adapted: back to the offline network."""
        if self.online is not None:
            self.identifier = RiseIdentifier(self.offline_network, self.ts, self.online)
        self._model = TransitionModel(self.offline_network, self.q, self.ts)

    # --- streaming interface -------------------------------------------------------------
    def start(self, goals, z0, *, initial_goal=None) -> None:
        """Begin a reach: candidate goals, the first measurement, the first intention guess.

        Args:
            goals: candidate goals, shape (k, 3) [m] (GradEM uses them only to report the
                nearest candidate and for its initial guess).
            z0: first measurement, shape (m,).
            initial_goal: g_hat_0 (default: the first candidate).
        """
        self.goals = check_goals(goals, self.network.n_g)
        z0 = check_measurements(np.asarray(z0, dtype=np.float64)[None], self.h.shape[0])[0]
        x0 = self.h_pinv @ z0
        self.filter = ExtendedKalmanFilter(x0, self.p0, self.q, self.h, self.r)
        self.g_hat = self.goals[0].copy() if initial_goal is None else np.asarray(initial_goal, dtype=np.float64).copy()
        self.xbar_prev = x0
        self.cost = np.zeros(len(self.goals))
        self.history: list[StepStatistics] = []
        if self.identifier is not None:
            self.identifier.reset(x0, self.g_hat)

    def update(self, z) -> np.ndarray:
        """Process one measurement (E-step, M-step, online update); returns g_hat_t, shape (3,)."""
        z = self.filter.check_measurement(z)
        model = self._model
        g_prev = self.g_hat
        step = self.filter.step(z, lambda x: model(x, g_prev))
        xbar = self.h_pinv @ z
        if self.q_terms == "full":
            stats = model.statistics(self.xbar_prev, xbar, step.x, step.p, step.x_prev, step.p_prev, step.p_cross)
        else:
            zero = np.zeros_like(step.p)
            stats = model.statistics(self.xbar_prev, xbar, xbar, zero, self.xbar_prev, zero, zero)
        self.xbar_prev = xbar
        if self.m_step == "direct":
            self.cost = self.cost + expected_transition_cost(model, stats, self.goals)[0]
            self.g_hat = self.goals[int(np.argmin(self.cost))].copy()
        else:
            self.history.append(stats)
            self.g_hat = self._newton(stack_statistics(self.history), self.g_hat)
        if self.identifier is not None:
            self.identifier.step(step.x, self.g_hat)
            self._model = TransitionModel(self.identifier.network, self.q, self.ts)
        return self.g_hat

    def _newton(self, stats: StepStatistics, g: np.ndarray) -> np.ndarray:
        eps = 1e-4  # [m] central-difference step for the Hessian
        probes = np.vstack([np.zeros(3), eps * np.eye(3), -eps * np.eye(3)])
        for _ in range(self.newton_iterations):
            _, grads = expected_transition_cost(self._model, stats, g + probes, gradient=True)
            grad = grads[0]
            hess = (grads[1:4] - grads[4:7]).T / (2 * eps)
            hess = 0.5 * (hess + hess.T)
            vals, vecs = np.linalg.eigh(hess)
            floor = max(1e-6 * np.abs(vals).max(), 1e-9)
            step = -(vecs / np.maximum(vals, floor)) @ (vecs.T @ grad)
            norm = np.linalg.norm(step)
            if norm > self.max_step:
                step *= self.max_step / norm
            g = g + step
            if norm < 1e-6:
                break
        return g

    def nearest_candidate(self, g: np.ndarray) -> int:
        return int(np.argmin(np.linalg.norm(self.goals - g, axis=1)))

    # --- batch interface -----------------------------------------------------------------
    def infer(self, z, goals, *, initial_goal=None) -> AnieResult:
        """Run over a whole reach's measurements ``z`` (T, m) with candidate ``goals`` (k, 3)."""
        z = check_measurements(z, self.h.shape[0])
        self.start(goals, z[0], initial_goal=initial_goal)
        n, k = len(z), len(self.goals)
        indices = np.empty(n, dtype=int)
        estimates = np.empty((n, 3))
        costs = np.full((n, k), np.nan)
        states = np.empty((n, self.h.shape[1]))
        seconds = np.zeros(n)
        indices[0], estimates[0], states[0] = self.nearest_candidate(self.g_hat), self.g_hat, self.filter.x
        costs[0] = self.cost if self.m_step == "direct" else np.nan
        for i in range(1, n):
            tic = time.perf_counter()
            g = self.update(z[i])
            seconds[i] = time.perf_counter() - tic
            indices[i], estimates[i], states[i] = self.nearest_candidate(g), g, self.filter.x
            if self.m_step == "direct":
                costs[i] = self.cost
        return AnieResult(indices=indices, goals=estimates, costs=costs, states=states, frame_seconds=seconds)
