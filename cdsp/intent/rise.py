"""Online model update: the RISE state identifier and its weight laws (seed eqs. 2.5.1-2.5.3).

The identifier ``xhat_id' = W^T sigma(U^T s_hat) + mu`` with ``s_hat = [xhat_id; g_hat; 1]``
tracks the state estimate ``x`` of the EKF through the RISE feedback

    mu = k x~ - k x~_0 + nu,    nu' = (k alpha + gamma) x~ + beta_1 sgn(x~),    x~ = x - xhat_id,

and its identification error drives the weights:

    W'   = proj(Gamma_W  sigma' U_x^T xhat_id' x~^T)
    U_x' = proj(Gamma_Ux xhat_id' x~^T W^T sigma')
    U_g' = proj(Gamma_Ug g_hat'   x~^T W^T sigma')

with ``sigma'`` the diagonal matrix of sigmoid derivatives at ``U^T s_hat`` and ``g_hat'`` the
finite-difference derivative of the intention estimate (seed section 2.5). The bias row of U
is not adapted (the seed adapts only the rows of x and g).

Choices where the seed is silent: continuous time is integrated by explicit Euler with the
frame period; ``proj`` is the standard smooth-ball projection (remove the outward radial part
of the update when a weight matrix is on or outside its ball, then rescale onto the ball) with
each ball's radius ``weight_bound`` times the matrix's norm when the identifier is created.
The identifier's state (xhat_id, nu, x~_0) is reset at the start of each reach; the weights
carry over, so the model keeps adapting to the same person across reaches.

Measured (``cdsp bench intent``, experiment 2): with the seed's gains these laws raise the
model's one-step velocity error on new subjects' true states (0.093 -> 0.22 m/s) and lower
ANIE's accuracy; :mod:`cdsp.intent.adaptation` is the alternative the benchmark uses.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.intent.network import SigmoidNetwork, sigmoid


@dataclasses.dataclass(frozen=True)
class RiseGains:
    """Gains of the identifier (seed defaults) and the projection radius factor."""

    k: float = 20.0
    alpha: float = 5.0
    gamma: float = 50.0
    beta1: float = 1.25
    gamma_w: float = 0.1
    gamma_ux: float = 0.2
    gamma_ug: float = 0.2
    weight_bound: float = 2.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"RISE gain {field.name} must be a positive number, got {value}")


def project(theta: np.ndarray, update: np.ndarray, bound: float) -> np.ndarray:
    """The projection operator: on or outside the ball |theta| <= bound, drop the outward part."""
    norm2 = float(np.sum(theta * theta))
    outward = float(np.sum(theta * update))
    if norm2 >= bound * bound and outward > 0:
        return update - (outward / norm2) * theta
    return update


def _onto_ball(theta: np.ndarray, bound: float) -> np.ndarray:
    norm = float(np.linalg.norm(theta))
    return theta if norm <= bound else theta * (bound / norm)


class RiseIdentifier:
    """The state identifier with RISE feedback and projected gradient weight updates.

    Args:
        network: the offline model; its weights are the starting point.
        ts: integration step (frame period) [s].
        gains: :class:`RiseGains` (seed defaults).
    """

    def __init__(self, network: SigmoidNetwork, ts: float, gains: RiseGains | None = None) -> None:
        if network.n_out != network.n_x:
            raise ParameterError(f"the identifier needs a network with n_out == n_x, got {network.n_out} and {network.n_x}")
        if not (np.isfinite(ts) and ts > 0):
            raise ParameterError(f"ts must be a positive number of seconds, got {ts}")
        self.gains = gains or RiseGains()
        self.ts = float(ts)
        self.w = network.w.copy()
        self.u = network.u.copy()
        self._n_x, self._n_g = network.n_x, network.n_g
        factor = self.gains.weight_bound
        self._bounds = (
            factor * max(np.linalg.norm(self.w), 1e-6),
            factor * max(np.linalg.norm(network.u_x), 1e-6),
            factor * max(np.linalg.norm(network.u_g), 1e-6),
        )
        self.x_id = np.zeros(self._n_x)
        self.nu = np.zeros(self._n_x)
        self.error0 = np.zeros(self._n_x)
        self.g_prev: np.ndarray | None = None

    @property
    def network(self) -> SigmoidNetwork:
        """The current (adapted) model."""
        return SigmoidNetwork(u=self.u, w=self.w, n_x=self._n_x, n_g=self._n_g)

    def reset(self, x0: np.ndarray, g0: np.ndarray) -> None:
        """Start a new reach at state ``x0`` with intention ``g0`` (weights are kept)."""
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (self._n_x,) or not np.all(np.isfinite(x0)):
            raise ParameterError(f"expected a finite state of shape ({self._n_x},), got {x0.shape}")
        self.x_id = x0.copy()
        self.nu = np.zeros(self._n_x)
        self.error0 = np.zeros(self._n_x)  # x~(0) = x0 - xhat_id(0) = 0
        self.g_prev = np.asarray(g0, dtype=np.float64).copy()

    def step(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Advance one frame towards the state estimate ``x`` under intention ``g``.

        Args:
            x: the EKF's state estimate at this frame, shape (n_x,).
            g: the current intention estimate, shape (n_g,).

        Returns:
            The identification error ``x~ = x - xhat_id`` before the step, shape (n_x,).
        """
        gains, ts = self.gains, self.ts
        g = np.asarray(g, dtype=np.float64)
        g_dot = np.zeros(self._n_g) if self.g_prev is None else (g - self.g_prev) / ts
        self.g_prev = g.copy()
        n_x, n_g = self._n_x, self._n_g
        u_x, u_g, u_b = self.u[:n_x], self.u[n_x : n_x + n_g], self.u[-1]
        error = x - self.x_id
        mu = gains.k * error - gains.k * self.error0 + self.nu
        act = self.x_id @ u_x + g @ u_g + u_b
        s = sigmoid(act)
        ds = s * (1.0 - s)
        x_id_dot = s @ self.w + mu
        back = (self.w @ error) * ds  # sigma' W x~, shape (h,)
        w_dot = gains.gamma_w * np.outer(ds * (x_id_dot @ u_x), error)
        ux_dot = gains.gamma_ux * np.outer(x_id_dot, back)
        ug_dot = gains.gamma_ug * np.outer(g_dot, back)
        bw, bx, bg = self._bounds
        self.w = _onto_ball(self.w + ts * project(self.w, w_dot, bw), bw)
        new_ux = _onto_ball(u_x + ts * project(u_x, ux_dot, bx), bx)
        new_ug = _onto_ball(u_g + ts * project(u_g, ug_dot, bg), bg)
        self.u = np.vstack([new_ux, new_ug, u_b[None]])
        self.nu = self.nu + ts * ((gains.k * gains.alpha + gains.gamma) * error + gains.beta1 * np.sign(error))
        self.x_id = self.x_id + ts * x_id_dot
        return error
