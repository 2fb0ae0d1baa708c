"""ANIE: the adaptive-neural-intention estimator (seed chapter 2, Algorithm 2.1).

Every frame:

1. E-step: one EKF step of ``x_t = f(x_{t-1}, g) + w`` (the network model, Euler-discretised;
   g = g_hat_{t-1} with the seed's shared E-step, or each candidate under its own EKF, below) with the measurement ``z_t = H x_t + v``, giving ``x_t|t``, ``P_t|t``
   and the lag-one joint of ``(x_{t-1}, x_t)`` (:mod:`cdsp.intent.ekf`).
2. M-step: maximise ``Q(g, g_hat)`` (:mod:`cdsp.intent.q_function`), whose terms are
   accumulated over the frames seen so far (the seed's "iterative form"), either
   - ``"direct"``: over the finite set of candidate goals (eq. 2.4.17), or
   - ``"gradem"``: a few Newton iterations over g in R^3 (GradEM, eq. 2.4.16) with the
     analytic gradient and a Hessian by central differences of it, from the previous estimate.
3. Online model update (optional): the RISE identifier's weight laws
   (:mod:`cdsp.intent.rise`: integrated over each frame in sub-steps, in normalised units,
   with g_hat from the M-step), or the reach-by-reach output-layer refit by least squares
   (:mod:`cdsp.intent.adaptation`), our alternative.

Constructor defaults are the seed's: P0 = 0.2 I, Q = 0.1 I, Sigma_z = 0.2 I, Ts = 1/30 s;
``cdsp bench intent`` passes calibrated levels instead (:mod:`cdsp.intent.calibration`: with
0.1 I the covariance terms of Q swamp the data). The state is initialised to the first
measurement mapped to the state (``x0 = H^T z_0``, H orthogonal).

Choices where the seed is silent: each frame's Q term is evaluated once, with the weights
and the E-step estimates of its own frame (online learning changes the weights later; the old
terms are not re-evaluated) for ``"direct"``; ``"gradem"`` keeps every frame's reduced terms
and re-evaluates the sum at each Newton iterate (cost grows with the frames seen). Newton
steps are taken on the cost ``-2 Q`` with its Hessian made positive definite (eigenvalues
floored) and the step clipped to ``max_step`` metres, so a non-concave Q never sends g away.

E-step per candidate (``e_step="per_goal"``, the default with ``"direct"``): the seed runs
one EKF under the previous estimate g_hat and evaluates ``Q(g, g_hat)`` for every g with
those states. On the synthetic reaches that locks onto the first guess: the filtered states
lean towards g_hat's predictions, and the expansion's first-order and covariance terms reward
the same goal (``cdsp bench intent`` measures both, see its ablation). Over a finite candidate
set the direct M-step can instead evaluate each candidate under its own E-step: one EKF per
candidate g_k, and ``Q(g_k, g_k)``. This is still the seed's approximate E-M (the same Q
function, eq. 2.4.14, the same direct evaluation, eq. 2.4.17); the measurement terms of eq.
2.4.14 now differ between candidates and are included. The shared E-step
(``e_step="shared"``) is the seed's and is what GradEM uses (g continuous).

``forgetting`` (our addition, default 1 = the seed's plain sum) discounts old frames
(``cost_t = lambda cost_{t-1} + c_t``), so that a change of mind mid-reach can be followed.

``q_terms="point"`` keeps only the zeroth-order term of the expansion, the transition cost at
the linearisation points (the measurements): a cheaper, filter-free variant, benchmarked too.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.intent.adaptation import SubjectAdaptation
from cdsp.intent.ekf import ExtendedKalmanFilter
from cdsp.intent.network import SigmoidNetwork
from cdsp.intent.q_function import (
    StepStatistics,
    TransitionModel,
    expected_transition_cost,
    stack_statistics,
)
from cdsp.intent.rise import DEFAULT_SUBSTEPS, Normalisation, RiseGains, RiseIdentifier

M_STEPS = ("direct", "gradem")
E_STEPS = ("per_goal", "shared")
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
        identifier_error: with RISE, the RMS over components of the identifier's error
            ``x~`` (normalised units) at each frame, shape (T,) (0 at the first frame);
            otherwise None.
    """

    indices: np.ndarray
    goals: np.ndarray
    costs: np.ndarray
    states: np.ndarray
    frame_seconds: np.ndarray
    identifier_error: np.ndarray | None = None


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
        online_substeps: the RISE laws' internal Euler steps per frame.
        online_normalisation: the units the RISE laws run in
            (:class:`~cdsp.intent.rise.Normalisation`; default physical units).
        q_terms: ``"full"`` (eq. 2.4.14 with the E-step's means, covariances and
            cross-covariance) or ``"point"`` (only ``V_t(xbar_t, xbar_{t-1}, g)``, the
            expansion's zeroth-order term). See the module docstring for why both exist.
        e_step: ``"per_goal"`` (one EKF per candidate; ``"direct"`` only) or ``"shared"``
            (one EKF under g_hat, the seed's); default per_goal for direct, shared for gradem.
        forgetting: discount lambda in (0, 1] of the accumulated Q terms per frame
            (``"direct"``; GradEM sums every frame).
        adaptation: reach-by-reach adaptation to the person (:mod:`cdsp.intent.adaptation`),
            fed by :meth:`infer` at the end of each reach with its final estimate.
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
        online_substeps: int = DEFAULT_SUBSTEPS,
        online_normalisation: Normalisation | None = None,
        q_terms: str = "full",
        e_step: str | None = None,
        forgetting: float = 1.0,
        adaptation: SubjectAdaptation | None = None,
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
        e_step = ("per_goal" if m_step == "direct" else "shared") if e_step is None else e_step
        if e_step not in E_STEPS:
            raise ParameterError(f"e_step must be one of {E_STEPS}, got {e_step!r}")
        if e_step == "per_goal" and m_step != "direct":
            raise ParameterError("e_step='per_goal' needs the finite candidate set of m_step='direct'")
        self.e_step = e_step
        if not (np.isfinite(forgetting) and 0.0 < forgetting <= 1.0):
            raise ParameterError(f"forgetting must be in (0, 1], got {forgetting}")
        self.forgetting = float(forgetting)
        self.r_inv = np.linalg.inv(self.r)
        self.newton_iterations = int(newton_iterations)
        self.max_step = float(max_step)
        self.offline_network = network
        self.online = online
        self._rise_options = {"substeps": online_substeps, "normalisation": online_normalisation}
        self.identifier = self._new_identifier(network)
        if adaptation is not None and adaptation.offline is not network:
            raise ParameterError("the adaptation must start from the same network as the estimator")
        self.adaptation = adaptation
        self._model = TransitionModel(network, self.q, self.ts)

    def _new_identifier(self, network: SigmoidNetwork) -> RiseIdentifier | None:
        return None if self.online is None else RiseIdentifier(network, self.ts, self.online, **self._rise_options)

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
        self.identifier = self._new_identifier(self.offline_network)
        if self.adaptation is not None:
            self.adaptation.reset()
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
        n_filters = len(self.goals) if self.e_step == "per_goal" else 1
        self.filters = [ExtendedKalmanFilter(x0, self.p0, self.q, self.h, self.r) for _ in range(n_filters)]
        self.g_hat = self.goals[0].copy() if initial_goal is None else np.asarray(initial_goal, dtype=np.float64).copy()
        self.xbar_prev = x0
        self.cost = np.zeros(len(self.goals))
        self.history: list[StepStatistics] = []
        if self.identifier is not None:
            self.identifier.reset(x0, self.g_hat)

    @property
    def filter(self) -> ExtendedKalmanFilter:
        """The EKF of the current estimate (the only one with the shared E-step)."""
        return self.filters[self.nearest_candidate(self.g_hat) if self.e_step == "per_goal" else 0]

    def _statistics(self, step, xbar: np.ndarray) -> StepStatistics:
        if self.q_terms == "full":
            return self._model.statistics(self.xbar_prev, xbar, step.x, step.p, step.x_prev, step.p_prev, step.p_cross)
        zero = np.zeros_like(step.p)
        return self._model.statistics(self.xbar_prev, xbar, xbar, zero, self.xbar_prev, zero, zero)

    def _measurement_cost(self, z: np.ndarray, step) -> float:
        """``-2`` times the measurement part of Q (seed eq. 2.4.14) for one frame, g-free constants left out."""
        if self.q_terms == "point":
            return 0.0  # x_hat = xbar = H^+ z and P = 0: the term is a constant
        residual = z - self.h @ step.x
        return float(residual @ self.r_inv @ residual + np.sum(self.r_inv * (self.h @ step.p @ self.h.T)))

    def update(self, z) -> np.ndarray:
        """Process one measurement (E-step, M-step, online update); returns g_hat_t, shape (3,)."""
        z = self.filters[0].check_measurement(z)
        model = self._model
        xbar = self.h_pinv @ z
        if self.e_step == "per_goal":
            frame_cost = np.empty(len(self.goals))
            steps = []
            for j, (ekf, goal) in enumerate(zip(self.filters, self.goals)):
                step = ekf.step(z, lambda x, goal=goal: model(x, goal))
                stats = self._statistics(step, xbar)
                frame_cost[j] = expected_transition_cost(model, stats, goal)[0][0] + self._measurement_cost(z, step)
                steps.append(step)
            self.cost = self.forgetting * self.cost + frame_cost
            best = int(np.argmin(self.cost))
            self.g_hat = self.goals[best].copy()
            state = steps[best].x
        else:
            g_prev = self.g_hat
            step = self.filters[0].step(z, lambda x: model(x, g_prev))
            stats = self._statistics(step, xbar)
            if self.m_step == "direct":
                self.cost = self.forgetting * self.cost + expected_transition_cost(model, stats, self.goals)[0]
                self.g_hat = self.goals[int(np.argmin(self.cost))].copy()
            else:
                self.history.append(stats)
                self.g_hat = self._newton(stack_statistics(self.history), self.g_hat)
            state = step.x
        self.xbar_prev = xbar
        if self.identifier is not None:
            error = self.identifier.step(state, self.g_hat)
            self.identifier_error = float(np.sqrt(np.mean(error**2)))
            if self.identifier.adapting:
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
        id_error = None if self.identifier is None else np.zeros(n)
        indices[0], estimates[0], states[0] = self.nearest_candidate(self.g_hat), self.g_hat, self.filter.x
        costs[0] = self.cost if self.m_step == "direct" else np.nan
        for i in range(1, n):
            tic = time.perf_counter()
            g = self.update(z[i])
            seconds[i] = time.perf_counter() - tic
            indices[i], estimates[i], states[i] = self.nearest_candidate(g), g, self.filter.x
            if self.m_step == "direct":
                costs[i] = self.cost
            if id_error is not None:
                id_error[i] = self.identifier_error
        if self.adaptation is not None:
            self.adaptation.add_reach(z @ self.h_pinv.T, self.goals[indices[-1]])
            self._model = TransitionModel(self.adaptation.network, self.q, self.ts)
        return AnieResult(indices=indices, goals=estimates, costs=costs, states=states, frame_seconds=seconds,
                          identifier_error=id_error)
