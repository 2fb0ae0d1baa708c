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

How the continuous-time laws are run (the seed is silent; these are our choices):

- **Sub-steps.** The laws are integrated by explicit Euler at an internal step ``Ts /
  substeps``, finer than the frame. Between two frames the EKF's estimate is interpolated
  linearly from ``x_{t-1}`` to ``x_t`` and the intention estimate likewise (so ``g_hat'`` is
  the derivative of the interpolant: ``(g_t - g_{t-1}) / Ts`` over the frame); sub-step ``j``
  tracks the interpolant at its end, ``t_{t-1} + (j + 1) Ts / substeps``, so one sub-step is
  the plain once-per-frame Euler step. With the seed's gains the feedback's natural frequency
  is ``sqrt(k alpha + gamma) ~ 12 rad/s`` with ``k = 20 /s``: one Euler step per 30 Hz frame
  (``k Ts = 0.67``) is at the edge of stability and the weight laws run away.
- **Normalised units** (:class:`Normalisation`). The identifier and the weight laws run on
  ``xi = x / s_x`` and ``gamma = g / s_g``, with ``s_x``, ``s_g`` the spreads (standard
  deviations) of the training states and goals, so the network's inputs have unit spread as
  in its training (:func:`cdsp.intent.network.train_network`), and the network's outputs are
  scaled separately by their own spread ``s_v`` over the training data (the offline
  network's outputs, :meth:`Normalisation.for_network`), so that they have unit spread too.
  The weights in these units are ``U_xi = [diag(s_x) U_x; diag(s_g) U_g; u_bias]`` and
  ``W_v = W diag(1 / s_v)``: the normalised network ``v = W_v^T sigma(U_xi^T [xi; gamma; 1])``
  outputs ``v = xdot / s_v``. Both are folded back exactly (``U_x = diag(1 / s_x) U_xi``,
  ``W = W_v diag(s_v)``) into the physical network that the EKF uses.

  The identifier's dynamics in these units (derived, not chosen): ``xi = x / s_x`` gives
  ``xi' = xdot / s_x = (s_v / s_x) v``, so the identifier integrates

      xihat_id' = D W_v^T sigma(U_xi^T [xihat_id; gamma; 1]) + mu,    D = diag(s_v / s_x) [1/s],

  which is the physical identifier ``xhat' = W^T sigma(.) + s_x mu`` exactly (mapped by
  ``xhat = s_x xihat``; with ``s_v = s_x``, ``D = I`` and the network in the state's units, the
  previous scheme). The RISE feedback ``mu`` acts on ``x~ = xi - xihat_id`` as written. The
  weight laws come from the Lyapunov analysis, where the parameter errors enter through the
  cross term ``x~^T (xi' - xihat_id') = x~^T D (W_v^T sigma - What_v^T sigmahat) + ...``: the
  network's output reaches the error only through ``D``, so in every law the seed's ``x~`` is
  replaced by ``D x~`` (the error seen in the output's units)::

      W_v'  = proj(Gamma_W  sigma' U_x^T xihat_id' (D x~)^T)
      U_x'  = proj(Gamma_Ux xihat_id' (D x~)^T W_v^T sigma')
      U_g'  = proj(Gamma_Ug gamma'    (D x~)^T W_v^T sigma')

  (the U laws are the same as with ``W diag(1 / s_x)`` and ``x~``; the W law is not.) In
  physical units (metres) the seed's gains act on weights of size ``|U_x| ~ 100``; in these
  units on weights of order one, as in the seed's toolbox-normalised network.
- ``proj`` is the standard smooth-ball projection (remove the outward radial part of the
  update when a weight matrix is on or outside its ball, then rescale onto the ball) with
  each ball's radius ``weight_bound`` times the matrix's norm when the identifier is created.
- The identifier's state (xhat_id, nu, x~_0) is reset at the start of each reach; the weights
  carry over, so the model keeps adapting to the same person across reaches.

With all adaptation gains zero (``RiseGains(gamma_w=0, gamma_ux=0, gamma_ug=0)``) the
weights never change and the estimator is the offline one (tested). The identifier's error
``x~`` (normalised units), the quantity whose convergence the seed proves, is returned by
:meth:`RiseIdentifier.step` frame by frame.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.intent.network import SigmoidNetwork, sigmoid

#: Default internal steps per frame: at 30 Hz a step of 1/600 s, so ``k h = 0.033`` and
#: ``sqrt(k alpha + gamma) h = 0.02`` with the seed's gains (Euler well inside its stability region).
DEFAULT_SUBSTEPS = 20


@dataclasses.dataclass(frozen=True)
class RiseGains:
    """Gains of the identifier (seed defaults) and the projection radius factor.

    The feedback gains ``k, alpha, gamma, beta1`` must be positive; the adaptation gains
    ``gamma_w, gamma_ux, gamma_ug`` (learning rates) may be zero (no adaptation).
    """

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
            adaptation = field.name.startswith("gamma_")
            if not (np.isfinite(value) and (value >= 0 if adaptation else value > 0)):
                kind = "a non-negative" if adaptation else "a positive"
                raise ParameterError(f"RISE gain {field.name} must be {kind} number, got {value}")

    def scaled(self, factor: float) -> RiseGains:
        """These gains with the adaptation gains (Gamma_W, Gamma_Ux, Gamma_Ug) times ``factor``."""
        if not (np.isfinite(factor) and factor >= 0):
            raise ParameterError(f"gain factor must be a non-negative number, got {factor}")
        return dataclasses.replace(self, gamma_w=self.gamma_w * factor, gamma_ux=self.gamma_ux * factor,
                                   gamma_ug=self.gamma_ug * factor)  # fmt: skip


@dataclasses.dataclass(frozen=True, eq=False)
class Normalisation:
    """Per-component scales: ``xi = x / state``, ``gamma = g / goal``, network output ``v = xdot / output``.

    Attributes:
        state: shape (n_x,), positive [m, m/s].
        goal: shape (n_g,), positive [m].
        output: shape (n_out,), positive [m/s, m/s^2]; default (None) the state scales, i.e.
            ``D = output / state = 1`` and the network's outputs in the state's units per second.
    """

    state: np.ndarray
    goal: np.ndarray
    output: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.output is None:
            object.__setattr__(self, "output", self.state)
        for name in ("state", "goal", "output"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.ndim != 1 or not np.all(np.isfinite(value)) or not np.all(value > 0):
                raise ParameterError(f"normalisation {name} scales must be a finite positive vector, got {value}")
            object.__setattr__(self, name, value)

    @property
    def rate(self) -> np.ndarray:
        """``D = output / state`` [1/s]: ``xi' = D v`` (needs n_out == n_x)."""
        return self.output / self.state

    @classmethod
    def identity(cls, n_x: int, n_g: int = 3) -> Normalisation:
        """Physical units (every scale 1)."""
        return cls(np.ones(n_x), np.ones(n_g), np.ones(n_x))

    @classmethod
    def from_training(cls, states, goals, outputs=None, floor: float = 0.1,
                      output_floor: float = 1e-3) -> Normalisation:  # fmt: skip
        """Standard deviations of training states (n, n_x), goals (n, n_g) and, optionally, network
        outputs (n, n_out) (without: the state scales, ``D = 1``). The state and goal spreads are
        floored at ``floor`` times the largest of their kind (a coordinate that barely varies,
        such as the heights of the goals, must not blow up); the output spreads, which mix m/s
        and m/s^2, only at ``output_floor`` times the largest (a constant output)."""
        x = np.asarray(states, dtype=np.float64)
        g = np.asarray(goals, dtype=np.float64)
        if x.ndim != 2 or g.ndim != 2 or len(x) != len(g) or len(x) < 2:
            raise ParameterError(f"expected states (n, n_x) and goals (n, n_g) with n >= 2, got {x.shape}, {g.shape}")

        def spread(v: np.ndarray, factor: float) -> np.ndarray:
            s = v.std(axis=0)
            return np.maximum(s, factor * max(float(s.max()), 1e-9))

        if outputs is None:
            return cls(spread(x, floor), spread(g, floor))
        y = np.asarray(outputs, dtype=np.float64)
        if y.ndim != 2 or len(y) != len(x):
            raise ParameterError(f"expected outputs (n, n_out) with n = {len(x)}, got {y.shape}")
        return cls(spread(x, floor), spread(g, floor), spread(y, output_floor))

    @classmethod
    def for_network(cls, network: SigmoidNetwork, states, goals, floor: float = 0.1) -> Normalisation:
        """The units the RISE laws run in for ``network``: the spreads of the training states and goals,
        and of the network's own outputs over them, so that the normalised network's outputs have
        unit standard deviation over the training data (exactly, unless floored)."""
        x = np.asarray(states, dtype=np.float64)
        g = np.asarray(goals, dtype=np.float64)
        return cls.from_training(x, g, network(x, g), floor=floor)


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
        network: the offline model (physical units); its weights are the starting point.
        ts: frame period [s].
        gains: :class:`RiseGains` (seed defaults).
        substeps: internal Euler steps per frame (1: once per frame).
        normalisation: the units the laws run in (default: physical units).
    """

    def __init__(self, network: SigmoidNetwork, ts: float, gains: RiseGains | None = None, *,
                 substeps: int = DEFAULT_SUBSTEPS, normalisation: Normalisation | None = None) -> None:
        if network.n_out != network.n_x:
            raise ParameterError(f"the identifier needs a network with n_out == n_x, got {network.n_out} and {network.n_x}")
        if not (np.isfinite(ts) and ts > 0):
            raise ParameterError(f"ts must be a positive number of seconds, got {ts}")
        if int(substeps) != substeps or substeps < 1:
            raise ParameterError(f"substeps must be a positive integer, got {substeps}")
        n_x, n_g = network.n_x, network.n_g
        norm = Normalisation.identity(n_x, n_g) if normalisation is None else normalisation
        if norm.state.shape != (n_x,) or norm.goal.shape != (n_g,) or norm.output.shape != (n_x,):
            raise ParameterError(f"expected normalisation scales of shapes ({n_x},), ({n_g},) and ({n_x},), "
                                 f"got {norm.state.shape}, {norm.goal.shape} and {norm.output.shape}")  # fmt: skip
        self.gains = gains or RiseGains()
        self.ts = float(ts)
        self.substeps = int(substeps)
        self.normalisation = norm
        self.offline = network
        self._n_x, self._n_g = n_x, n_g
        # Weights in normalised units (see the module docstring).
        self.u_x = norm.state[:, None] * network.u_x
        self.u_g = norm.goal[:, None] * network.u_g
        self.u_b = network.u_bias.copy()
        self.w = network.w / norm.output[None, :]  # W_v: outputs v = xdot / s_v
        self._rate = norm.rate  # D = s_v / s_x: xi' = D v
        self._w0, self._ux0, self._ug0 = self.w.copy(), self.u_x.copy(), self.u_g.copy()
        factor = self.gains.weight_bound
        self._bounds = tuple(factor * max(float(np.linalg.norm(m)), 1e-6) for m in (self.w, self.u_x, self.u_g))
        self._network = network
        self.xi_id = np.zeros(n_x)
        self.nu = np.zeros(n_x)
        self.error0 = np.zeros(n_x)
        self.xi_prev = np.zeros(n_x)
        self.gamma_prev = np.zeros(n_g)
        self.steps = 0

    @property
    def adapting(self) -> bool:
        g = self.gains
        return g.gamma_w > 0 or g.gamma_ux > 0 or g.gamma_ug > 0

    @property
    def network(self) -> SigmoidNetwork:
        """The current (adapted) model in physical units."""
        return self._network

    def weight_change(self) -> float:
        """Relative change of all adapted weights (W_v, U_x, U_g) since creation, ``|theta - theta_0| / |theta_0|`` (normalised units)."""
        num = sum(float(np.sum((a - b) ** 2)) for a, b in ((self.w, self._w0), (self.u_x, self._ux0), (self.u_g, self._ug0)))
        den = sum(float(np.sum(b**2)) for b in (self._w0, self._ux0, self._ug0))
        return float(np.sqrt(num / max(den, 1e-300)))

    def _fold_back(self) -> SigmoidNetwork:
        norm = self.normalisation
        u = np.vstack([self.u_x / norm.state[:, None], self.u_g / norm.goal[:, None], self.u_b[None]])
        return self.offline.with_weights(u=u, w=self.w * norm.output[None, :])

    def reset(self, x0: np.ndarray, g0: np.ndarray) -> None:
        """Start a new reach at state ``x0`` with intention ``g0`` (weights are kept)."""
        x0 = np.asarray(x0, dtype=np.float64)
        g0 = np.asarray(g0, dtype=np.float64)
        if x0.shape != (self._n_x,) or not np.all(np.isfinite(x0)):
            raise ParameterError(f"expected a finite state of shape ({self._n_x},), got {x0.shape}")
        if g0.shape != (self._n_g,) or not np.all(np.isfinite(g0)):
            raise ParameterError(f"expected a finite goal of shape ({self._n_g},), got {g0.shape}")
        self.xi_id = x0 / self.normalisation.state
        self.xi_prev = self.xi_id.copy()
        self.nu = np.zeros(self._n_x)
        self.error0 = np.zeros(self._n_x)  # x~(0) = x0 - xhat_id(0) = 0
        self.gamma_prev = g0 / self.normalisation.goal

    def step(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Advance one frame towards the state estimate ``x`` under intention ``g``.

        Integrates ``substeps`` Euler steps over the frame, the target interpolated from the
        previous frame's ``x`` and ``g`` (or those of :meth:`reset`) to these.

        Args:
            x: the EKF's state estimate at this frame, shape (n_x,) [physical units].
            g: the current intention estimate, shape (n_g,) [m].

        Returns:
            The identification error ``x~ = xi - xihat_id`` at this frame's time, after its
            interval is integrated (normalised units), shape (n_x,).
        """
        gains, norm = self.gains, self.normalisation
        xi = np.asarray(x, dtype=np.float64) / norm.state
        gamma = np.asarray(g, dtype=np.float64) / norm.goal
        xi_prev, gamma_prev = self.xi_prev, self.gamma_prev
        h = self.ts / self.substeps
        gamma_dot = (gamma - gamma_prev) / self.ts
        feedback = gains.k * gains.alpha + gains.gamma
        rate = self._rate
        adapting = self.adapting
        bw, bx, bg = self._bounds
        for j in range(self.substeps):
            frac = (j + 1) / self.substeps
            target = xi_prev + frac * (xi - xi_prev)
            goal = gamma_prev + frac * (gamma - gamma_prev)
            error = target - self.xi_id
            mu = gains.k * (error - self.error0) + self.nu
            s = sigmoid(self.xi_id @ self.u_x + goal @ self.u_g + self.u_b)
            xi_dot = rate * (s @ self.w) + mu  # xi = x / s_x, v = xdot / s_v: xi' = (s_v / s_x) v + mu
            if adapting:
                ds = s * (1.0 - s)
                seen = rate * error  # D x~: the error as the network's output sees it
                back = (self.w @ seen) * ds  # sigma' W_v D x~, shape (h,)
                w_dot = gains.gamma_w * np.outer(ds * (xi_dot @ self.u_x), seen)
                ux_dot = gains.gamma_ux * np.outer(xi_dot, back)
                ug_dot = gains.gamma_ug * np.outer(gamma_dot, back)
                self.w = _onto_ball(self.w + h * project(self.w, w_dot, bw), bw)
                self.u_x = _onto_ball(self.u_x + h * project(self.u_x, ux_dot, bx), bx)
                self.u_g = _onto_ball(self.u_g + h * project(self.u_g, ug_dot, bg), bg)
            self.nu = self.nu + h * (feedback * error + gains.beta1 * np.sign(error))
            self.xi_id = self.xi_id + h * xi_dot
        self.xi_prev, self.gamma_prev = xi, gamma
        if adapting:
            self._network = self._fold_back()
        self.steps += 1
        return xi - self.xi_id
