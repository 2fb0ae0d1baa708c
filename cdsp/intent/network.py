"""The arm's motion model: a one-hidden-layer sigmoid network ``xdot = W^T sigma(U^T s)``.

Seed eq. (2.3.2): ``s = [x; g; 1]`` stacks the 24-dimensional arm state (positions, then
velocities, of shoulder, elbow, wrist and palm), the 3-D goal and a constant; ``U`` is
(n_in + 1, n_hidden) and ``W`` (n_hidden, n_out). The network is stored in physical units
(m, m/s, m/s^2): the input standardisation used for training is folded into ``U`` and the
output scaling into ``W``, so every consumer (EKF, Q function, RISE identifier) sees exactly
the seed's form.

Offline training (seed section 2.3.2) minimises ``K_alpha E_D + K_beta E_W``: the summed
squared error plus weight decay. The seed used MATLAB's Bayesian regularisation; here the
ratio ``K_beta / K_alpha`` is a fixed ``weight_decay`` (documented choice, no evidence
re-estimation). The weights start from a random ``U`` (inputs standardised, so the sigmoids
start in their responsive range) with the closed-form ridge solution for ``W`` (the problem
is linear in ``W`` for fixed ``U``), then ``U`` and ``W`` are refined together by L-BFGS
(scipy) on the same objective with its analytic gradient.

Goal-relative inputs (``inputs="goal_relative"``, our choice, not the seed's): the network is
trained on the shoulder, elbow and wrist positions relative to the goal (``p_j - g``), the
joint velocities and the palm-to-goal vector ``g - p_palm``, instead of the absolute ``[x; g]``.
Why: reaching towards a goal depends on where the goal is *relative to the arm*, and ten
training reaches give only ten distinct absolute goal values, too few for the network to
learn that relation from ``[x; g]`` (on the synthetic reaches the true goal's one-step
prediction cost was lowest in the first half of 50% of new reaches with absolute inputs
against 60% goal-relative; G-MMIE makes the same translation assumption). The map is linear,
``phi = M^T [x; g]``, so it folds exactly into the seed's form: ``U_phys = M U`` and the
stored network is still ``W^T sigma(U^T [x; g; 1])``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from scipy.optimize import minimize

from cdsp._arrays import readonly_copy
from cdsp.exceptions import ParameterError

#: Default number of hidden units (seed: "empirically chosen to be 50").
DEFAULT_HIDDEN = 50
#: Default weight-decay ratio K_beta / K_alpha, per sample, in standardised units.
DEFAULT_WEIGHT_DECAY = 1e-3
#: Input maps of :func:`train_network`.
INPUT_MAPS = ("absolute", "goal_relative")


def sigmoid(a: np.ndarray) -> np.ndarray:
    """Logistic function ``1 / (1 + exp(-a))``, overflow-free for large |a|."""
    return 0.5 * (1.0 + np.tanh(0.5 * a))


@dataclasses.dataclass(frozen=True, eq=False)
class SigmoidNetwork:
    """``y = W^T sigma(U^T [x; g; 1])`` with read-only weights.

    Attributes:
        u: shape (n_x + n_g + 1, n_hidden); row order x, then g, then the bias row.
        w: shape (n_hidden, n_out).
        n_x: state dimension (24 for the 4-point arm).
        n_g: goal dimension (3).
    """

    u: np.ndarray
    w: np.ndarray
    n_x: int
    n_g: int = 3

    def __post_init__(self) -> None:
        u = np.asarray(self.u, dtype=np.float64)
        w = np.asarray(self.w, dtype=np.float64)
        if u.ndim != 2 or w.ndim != 2 or u.shape[1] != w.shape[0] or u.shape[0] != self.n_x + self.n_g + 1:
            raise ParameterError(
                f"inconsistent network: U {u.shape}, W {w.shape}, n_x={self.n_x}, n_g={self.n_g} "
                f"(expected U of shape ({self.n_x + self.n_g + 1}, h) and W of shape (h, n_out))"
            )
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(w))):
            raise ParameterError("network weights contain NaN or inf")
        object.__setattr__(self, "u", readonly_copy(u))
        object.__setattr__(self, "w", readonly_copy(w))

    @property
    def n_hidden(self) -> int:
        return int(self.w.shape[0])

    @property
    def n_out(self) -> int:
        return int(self.w.shape[1])

    @property
    def u_x(self) -> np.ndarray:
        """Rows of U that multiply the state, shape (n_x, n_hidden)."""
        return self.u[: self.n_x]

    @property
    def u_g(self) -> np.ndarray:
        """Rows of U that multiply the goal, shape (n_g, n_hidden)."""
        return self.u[self.n_x : self.n_x + self.n_g]

    @property
    def u_bias(self) -> np.ndarray:
        """Bias row of U, shape (n_hidden,)."""
        return self.u[-1]

    def activations(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Hidden pre-activations ``U^T s``.

        Args:
            x: shape (..., n_x).
            g: shape (..., n_g), broadcast against ``x``.

        Returns:
            shape (..., n_hidden).
        """
        return x @ self.u_x + g @ self.u_g + self.u_bias

    def __call__(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The network output ``W^T sigma(U^T s)``, shape (..., n_out)."""
        return sigmoid(self.activations(x, g)) @ self.w

    def state_jacobian(self, x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Output and its Jacobian with respect to the state at one point.

        Args:
            x: shape (n_x,).
            g: shape (n_g,).

        Returns:
            ``(y, dy_dx)`` with shapes (n_out,) and (n_out, n_x):
            ``dy/dx = W^T diag(sigma') U_x^T``.
        """
        s = sigmoid(self.activations(x, g))
        ds = s * (1.0 - s)
        return s @ self.w, (self.w.T * ds) @ self.u_x.T

    def with_weights(self, u: np.ndarray | None = None, w: np.ndarray | None = None) -> SigmoidNetwork:
        """A copy with some weights replaced (used by the online update)."""
        return SigmoidNetwork(u=self.u if u is None else u, w=self.w if w is None else w, n_x=self.n_x, n_g=self.n_g)

    def to_dict(self) -> dict[str, Any]:
        return {"u": self.u.tolist(), "w": self.w.tolist(), "n_x": self.n_x, "n_g": self.n_g}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SigmoidNetwork:
        return cls(u=np.asarray(data["u"]), w=np.asarray(data["w"]), n_x=int(data["n_x"]), n_g=int(data["n_g"]))


def _check_training_data(states: Any, goals: Any, derivatives: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.asarray(states, dtype=np.float64)
    g = np.asarray(goals, dtype=np.float64)
    y = np.asarray(derivatives, dtype=np.float64)
    if x.ndim != 2 or g.ndim != 2 or y.ndim != 2 or not (len(x) == len(g) == len(y)):
        raise ParameterError(
            f"expected states (n, n_x), goals (n, n_g) and derivatives (n, n_out) with one row per "
            f"sample, got {x.shape}, {g.shape}, {y.shape}"
        )
    if len(x) < 2:
        raise ParameterError(f"expected at least 2 training samples, got {len(x)}")
    for name, value in (("states", x), ("goals", g), ("derivatives", y)):
        if not np.all(np.isfinite(value)):
            raise ParameterError(f"training {name} contain NaN or inf")
    return x, g, y


def input_map(kind: str, n_x: int, n_g: int = 3, n_points: int = 4) -> np.ndarray:
    """The linear map M, shape (n_x + n_g, m), with network features ``[x, g] @ M``.

    ``"absolute"`` is the identity (the seed's ``[x; g]``). ``"goal_relative"`` (needs the
    4-point arm layout: ``n_points`` positions then their velocities, 3-D each) gives
    ``[p_1 - g, p_2 - g, p_3 - g, velocities, g - p_4]`` (p_4 the palm); its last ``n_g`` columns take the
    place of the goal.
    """
    eye = np.eye(n_x + n_g)
    if kind == "absolute":
        return eye
    if kind != "goal_relative":
        raise ParameterError(f"inputs must be one of {INPUT_MAPS}, got {kind!r}")
    if n_g != 3 or n_x != 6 * n_points:
        raise ParameterError(f"goal_relative inputs need a state of {n_points} 3-D positions and velocities "
                             f"and a 3-D goal, got n_x={n_x}, n_g={n_g}")
    goal = eye[:, n_x:]
    positions = [eye[:, 3 * j : 3 * j + 3] - goal for j in range(n_points - 1)]  # the palm's is the last block
    palm = eye[:, 3 * (n_points - 1) : 3 * n_points]
    return np.hstack([*positions, eye[:, 3 * n_points : n_x], goal - palm])


def train_network(
    states: Any,
    goals: Any,
    derivatives: Any,
    *,
    n_hidden: int = DEFAULT_HIDDEN,
    weight_decay: float = DEFAULT_WEIGHT_DECAY,
    max_iterations: int = 400,
    seed: int = 0,
    inputs: str = "absolute",
) -> SigmoidNetwork:
    """Fit ``xdot = W^T sigma(U^T [x; g; 1])`` to labelled samples (seed section 2.3.2).

    Minimises, in standardised inputs and outputs,
    ``mean_i |y_i - W^T sigma(U^T s_i)|^2 + weight_decay (|U|^2 + |W|^2)``
    (the seed's ``K_alpha E_D + K_beta E_W`` up to a factor), from a random ``U`` and the
    ridge-optimal ``W``, by L-BFGS over both. Deterministic for a given ``seed``.

    Args:
        states: shape (n, n_x) [m, m/s].
        goals: shape (n, n_g) [m], the labelled goal of each sample's demonstration.
        derivatives: shape (n, n_out), the state derivatives to reproduce [m/s, m/s^2].
        n_hidden: hidden units.
        weight_decay: ratio K_beta / K_alpha (per sample, standardised units).
        max_iterations: L-BFGS iterations (0 keeps the random U and ridge W).
        seed: random generator seed for U.
        inputs: ``"absolute"`` (the seed's ``[x; g]``) or ``"goal_relative"`` (see the
            module docstring; folded back, so the result has the same form).

    Returns:
        The trained :class:`SigmoidNetwork` in physical units.
    """
    x, g, y = _check_training_data(states, goals, derivatives)
    if int(n_hidden) < 1:
        raise ParameterError(f"n_hidden must be >= 1, got {n_hidden}")
    if not (np.isfinite(weight_decay) and weight_decay >= 0):
        raise ParameterError(f"weight_decay must be >= 0, got {weight_decay}")
    n, n_x = x.shape
    n_g = g.shape[1]
    feature_map = input_map(inputs, n_x, n_g)
    features = np.hstack([x, g]) @ feature_map
    mean = features.mean(axis=0)
    # A floor on the spread: a coordinate that barely varies (goal heights) must not blow up.
    spread = np.maximum(features.std(axis=0), 1e-2 * max(features.std(axis=0).max(), 1e-12))
    out_scale = np.maximum(np.sqrt(np.mean(y**2, axis=0)), 1e-9)
    s_n = np.hstack([(features - mean) / spread, np.ones((n, 1))])
    y_n = y / out_scale
    rng = np.random.default_rng(seed)
    n_in = s_n.shape[1]
    u0 = rng.normal(scale=1.0 / np.sqrt(n_in - 1), size=(n_in, int(n_hidden)))
    h0 = sigmoid(s_n @ u0)
    w0 = np.linalg.solve(h0.T @ h0 / n + weight_decay * np.eye(int(n_hidden)), h0.T @ y_n / n)

    shapes = (u0.shape, w0.shape)

    def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
        u = theta[: u0.size].reshape(shapes[0])
        w = theta[u0.size :].reshape(shapes[1])
        hidden = sigmoid(s_n @ u)
        residual = hidden @ w - y_n  # (n, n_out)
        value = np.sum(residual**2) / n + weight_decay * (np.sum(u**2) + np.sum(w**2))
        grad_w = 2.0 * hidden.T @ residual / n + 2.0 * weight_decay * w
        back = (2.0 * residual @ w.T / n) * hidden * (1.0 - hidden)
        grad_u = s_n.T @ back + 2.0 * weight_decay * u
        return float(value), np.concatenate([grad_u.ravel(), grad_w.ravel()])

    theta = np.concatenate([u0.ravel(), w0.ravel()])
    if max_iterations > 0:
        theta = minimize(objective, theta, jac=True, method="L-BFGS-B",
                         options={"maxiter": int(max_iterations)}).x
    u_n = theta[: u0.size].reshape(shapes[0])
    w_n = theta[u0.size :].reshape(shapes[1])
    # Fold the standardisation into the weights: U^T [ (in - mean)/spread ; 1 ] = U_phys^T [in; 1].
    u_feat = np.vstack([u_n[:-1] / spread[:, None], u_n[-1] - (mean / spread) @ u_n[:-1]])
    # And the input map: U_feat^T [M^T [x; g]; 1] = U_phys^T [x; g; 1] with U_phys = [M U_feat_rows; bias].
    u_phys = np.vstack([feature_map @ u_feat[:-1], u_feat[-1:]])
    return SigmoidNetwork(u=u_phys, w=w_n * out_scale[None, :], n_x=n_x, n_g=n_g)
