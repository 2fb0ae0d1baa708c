"""A learned time law: the demonstrations' timing on top of a certified field.

A time-invariant field ``xdot = f(x)`` has its speed fixed by the state, so it cannot wait at
a start where the demonstrations rest, nor keep their pace afterwards (see
``docs/orientation_timing.md``). A time law keeps the field's paths and changes only the
speed along them, with a positive factor ``rho``:

    xdot = rho(t, x) f(x),    rho_min <= rho <= rho_max

Since ``rho`` is a positive scalar, the virtual system ``ydot = rho sum_k h_k A_k y`` still
contracts in the field's metric M, at rate ``rho_min gamma`` instead of ``gamma``: every
reproduction still converges to the goal, from any start, and after the law's duration
``rho = 1`` (the field itself) from then on.

The factor makes the Lyapunov function ``V = z^T M z`` (``z`` the goal-centred state)
follow the demonstrations' mean progress ``V(t) / V(0) = l(t / T)``: feed-forward on the
rate ``l'`` plus a proportional correction towards the level,

    rho = (-l'(u) V0 + k (V - l(u) V0)) / (T (-dV/dt under f)),   u = t / T,

clipped to ``[rho_min, rho_max]``. ``dV/dt`` under ``f`` is negative away from the goal (the
certificate), so the factor is always defined. The law ends (``rho = 1``) once the
demonstrations' progress has passed ``LEVEL_END`` (they have arrived; the field only has to
converge). After a push or a goal change the law goes on from the new state: its reference
``V0`` is reset so that the state is on the demonstrated level at that time, and from there
``V`` falls at the demonstrated relative rate.

Coupling to the nominal reproduction. A factor changes only the speed along the field's
paths, and from a start the demonstrations never visited the field's path can stay far from
theirs for most of the motion (``docs/orientation_timing.md``). While the law runs, a rollout
is therefore also pulled towards the *nominal* reproduction ``p(t)``: a convex combination of
the same timed field's reproductions ``p_i(t)`` from the demonstrations' starts ``s_i``,
weighted by inverse squared distance of the rollout's start ``z0`` (in M) to each,

    zdot = rho f(z) + c(t) (p~(t) - z),   c(t) = (C / T) min(1, t / (r T)),
    p(t) = sum_i w_i p_i(t),   w_i ~ 1 / |z0 - s_i|_M^2,

a first-order tracking of ``p`` with time constant ``1 / c``, taken exactly over each step
(``z <- z + (1 - exp(-c dt)) (p~ - z)``, no overshoot for any ``dt``). The gain ramps up from
zero over the first fraction ``r`` of the motion (no pull at the start, where the
demonstrations rest). ``p~`` is ``p`` shrunk towards the goal wherever ``V(p)`` exceeds the
larger of ``V`` after the step's field part and ``COUPLING_BOUND`` times ``V(z0)``, so the pull
never takes a rollout above ``COUPLING_BOUND V(z0)`` (V is convex: a step towards ``p~`` ends
at most at the larger of the two). A start at the goal stays there, a start near it is not
dragged out along the demonstrated motion. From a demonstration's start the nominal is the
field's own reproduction (no pull); far from every start it is their mean. Why not the mean
start alone: demonstrations that start at clearly different places would all be pulled onto
one motion.

What the coupling keeps and what it gives up: every reproduction still converges to the goal
from any start, since the pull acts only while the law runs (not after a push or a goal
change, where the field and the restarted law take over) and keeps ``V <= COUPLING_BOUND
V(z0)``; after that the certified field alone converges from wherever the state is. While it
acts, ``V`` need not decrease (a rollout from a start nearer the goal than the demonstrated
motion may be pulled out towards it, up to the bound), so the rate ``rho_min gamma`` holds only
for uncoupled laws.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates.constant_metric import ConstantMetricCertificate
from cdsp.exceptions import ParameterError

if TYPE_CHECKING:
    from cdsp.primitives.position import PositionPrimitive

#: A field on goal-centred states, (n, d) -> (n, d).
CentredVelocity = Callable[[np.ndarray], np.ndarray]

#: Knots of the progress curve l(u) on u in [0, 1].
N_KNOTS = 101
#: Bounds of the speed factor. The certified rate while the law runs is gamma * RHO_MIN.
RHO_MIN = 0.01
RHO_MAX = 10.0
#: Widest bounds a law may have (a stored law is checked against them).
RHO_LIMITS = (1e-3, 1e3)
#: The law ends where the demonstrations' V/V0 falls below this.
LEVEL_END = 1e-3
#: Gain of the correction towards the demonstrated level (per duration).
GAIN = 15.0
#: Gain of the coupling to the nominal reproduction (per duration; 0: no coupling) and the
#: fraction of the duration over which it ramps up from 0.
COUPLING = 40.0
COUPLING_RAMP = 0.1
#: The coupling never takes V above this many times its value at the rollout's start.
COUPLING_BOUND = 4.0


@dataclasses.dataclass(frozen=True, eq=False)
class TimeLaw:
    """The demonstrations' progress ``V/V0 = l(t/T)`` and the factor that tracks it.

    Attributes:
        level: l at ``N`` equally spaced knots of ``u = t / T`` in [0, 1], non-increasing
            from 1.
        duration: T [s] (the demonstrations' mean duration).
        gain: k, the correction towards the level per duration.
        rho_min, rho_max: bounds of the factor.
        nominal_starts: the demonstrations' starts (goal-centred, shape (m, d)), where the
            nominal reproductions start; None: no coupling.
        coupling: C, the coupling gain to the nominal reproduction per duration (0: none).
        coupling_ramp: r, the fraction of the duration over which the coupling ramps up.
    """

    level: np.ndarray
    duration: float
    gain: float = GAIN
    rho_min: float = RHO_MIN
    rho_max: float = RHO_MAX
    nominal_starts: np.ndarray | None = None
    coupling: float = COUPLING
    coupling_ramp: float = COUPLING_RAMP

    def __post_init__(self) -> None:
        level = np.asarray(self.level, dtype=np.float64)
        if level.ndim != 1 or len(level) < 2 or not np.all(np.isfinite(level)):
            raise ParameterError(f"a time law's level must be a finite curve of at least 2 knots, got shape {level.shape}")
        if abs(level[0] - 1.0) > 1e-9 or np.any(np.diff(level) > 1e-12) or level[-1] < 0.0:
            raise ParameterError("a time law's level must start at 1 and not increase (it is V/V0 along the motion)")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ParameterError(f"a time law's duration must be a positive number of seconds, got {self.duration}")
        if not (np.isfinite(self.gain) and self.gain >= 0):
            raise ParameterError(f"a time law's gain must be >= 0, got {self.gain}")
        low, high = RHO_LIMITS
        if not (low <= self.rho_min <= 1 <= self.rho_max <= high):
            raise ParameterError(f"a time law needs {low:g} <= rho_min <= 1 <= rho_max <= {high:g}, got {self.rho_min}, {self.rho_max}")
        if self.nominal_starts is not None:
            starts = np.asarray(self.nominal_starts, dtype=np.float64)
            if starts.ndim != 2 or len(starts) == 0 or not np.all(np.isfinite(starts)):
                raise ParameterError(f"a time law's nominal starts must be finite states of shape (m, d), got shape {starts.shape}"
                                     + ("" if np.all(np.isfinite(starts)) else " with non-finite values"))
            object.__setattr__(self, "nominal_starts", readonly_copy(starts))
        if not (np.isfinite(self.coupling) and self.coupling >= 0):
            raise ParameterError(f"a time law's coupling must be >= 0, got {self.coupling}")
        if not (np.isfinite(self.coupling_ramp) and 0 < self.coupling_ramp <= 1):
            raise ParameterError(f"a time law's coupling ramp must be in (0, 1] (a fraction of the duration), got {self.coupling_ramp}")
        object.__setattr__(self, "level", readonly_copy(level))
        object.__setattr__(self, "_knots", np.linspace(0.0, 1.0, len(level)))
        object.__setattr__(self, "_rate", np.gradient(level, self._knots))
        below = np.flatnonzero(level <= LEVEL_END)
        object.__setattr__(self, "_end", float(self._knots[below[0]]) if below.size else 1.0)

    @property
    def end(self) -> float:
        """The fraction of the duration after which the law has ended (``rho = 1``)."""
        return self._end

    @property
    def coupled(self) -> bool:
        """Whether rollouts are coupled to the nominal reproduction."""
        return self.nominal_starts is not None and self.coupling > 0

    def without_coupling(self) -> TimeLaw:
        """The same law without the coupling to the nominal reproduction."""
        return dataclasses.replace(self, coupling=0.0) if self.coupled else self

    def with_coupling(self, coupling: float = COUPLING) -> TimeLaw:
        """The same law coupled with gain ``coupling`` (per duration) to the nominal reproduction."""
        if self.nominal_starts is None:
            raise ParameterError("this time law has no nominal starts (saved before the coupling existed): fit it again to couple it")
        return self if coupling == self.coupling else dataclasses.replace(self, coupling=float(coupling))

    def restart(self, t: float, v_now: np.ndarray, duration: float | None = None) -> np.ndarray:
        """The reference ``V0`` that puts states with ``V = v_now`` on the level at time ``t``.

        For a push or a goal change: the law goes on from there without a jump in its factor's
        correction term.
        """
        duration = self.duration if duration is None else float(duration)
        level = np.interp(min(t / duration, 1.0), self._knots, self.level)
        return v_now / max(level, LEVEL_END)

    def factor(self, t: float, v_now: np.ndarray, v_start: np.ndarray, v_rate: np.ndarray, duration: float | None = None) -> np.ndarray:
        """The speed factor at time ``t`` [s] for states with ``V = v_now``.

        Args:
            t: time since the start of the reproduction [s].
            v_now: V of each state, shape (p,).
            v_start: V at the start of each reproduction, shape (p,).
            v_rate: dV/dt under the field at each state (negative), shape (p,).
            duration: the reproduction's duration [s]; default the law's.

        Returns:
            rho, shape (p,): 1 once the law has ended (``t >= end * duration``).
        """
        duration = self.duration if duration is None else float(duration)
        u = t / duration
        if u >= self._end:
            return np.ones_like(v_now)
        level = np.interp(u, self._knots, self.level)
        rate = np.interp(u, self._knots, self._rate)
        wanted = (-rate * v_start + self.gain * (v_now - level * v_start)) / duration
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = wanted / np.maximum(-v_rate, 1e-300)
        return np.clip(np.nan_to_num(rho, nan=1.0, posinf=self.rho_max), self.rho_min, self.rho_max)

    def describe(self) -> str:
        """One line for people (``cdsp fit``, ``cdsp info``)."""
        if self.coupled:
            guarantee = (f"coupled to the reproductions from the {len(self.nominal_starts)} demonstration starts, "
                         f"gain {self.coupling:g} per duration, V <= {COUPLING_BOUND:g} V(start) while coupled")
        else:
            guarantee = f"uncoupled, certified rate x {self.rho_min:g} while it runs"
        return f"time law over {self.duration:.3g} s (speed factor in [{self.rho_min:g}, {self.rho_max:g}]; {guarantee})"

    def __repr__(self) -> str:
        half = float(np.interp(0.5, self._knots, self.level))
        coupling = f", coupling={self.coupling:g} (ramp {self.coupling_ramp:g})" if self.coupled else ", uncoupled"
        return (f"TimeLaw(duration={self.duration:.4g} s, V/V0 at half time {half:.3g}, gain={self.gain:g}, "
                f"rho in [{self.rho_min:g}, {self.rho_max:g}]{coupling})")

    def to_dict(self) -> dict[str, Any]:
        data = {"level": self.level.tolist(), "duration": self.duration, "gain": self.gain,
                "rho_min": self.rho_min, "rho_max": self.rho_max}  # fmt: skip
        if self.nominal_starts is not None:
            data.update(nominal_starts=self.nominal_starts.tolist(), coupling=self.coupling, coupling_ramp=self.coupling_ramp)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TimeLaw:
        # files from before the coupling have no nominal starts: they load uncoupled
        start = data.get("nominal_starts")
        return cls(np.asarray(data["level"], dtype=np.float64), float(data["duration"]), float(data["gain"]),
                   float(data["rho_min"]), float(data["rho_max"]),
                   None if start is None else np.asarray(start, dtype=np.float64),
                   float(data.get("coupling", 0.0)), float(data.get("coupling_ramp", COUPLING_RAMP)))  # fmt: skip


def quadratic(a: np.ndarray, metric: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a_n^T M b_n`` for each row n of ``a`` and ``b`` (n, d)."""
    return np.einsum("ni,ij,nj->n", a, metric, b)


def timed_step(
    law: TimeLaw,
    velocity: CentredVelocity,
    metric: np.ndarray,
    z: np.ndarray,
    zdot: np.ndarray,
    t: float,
    dt: float,
    v_start: np.ndarray,
    duration: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of ``rho f`` from goal-centred states ``z`` (p, d) with ``zdot = f(z)``.

    Where ``rho > 1`` the step is split into ``ceil(rho)`` Euler steps, each start with its
    own count (a batch of starts gives the single rollouts, to rounding).

    Returns:
        The next states and the velocity ``rho f(z)`` at ``z``.
    """
    v_now = quadratic(z, metric, z)
    v_rate = 2.0 * quadratic(z, metric, zdot)
    rho = law.factor(t, v_now, v_start, v_rate, duration)[:, None]
    n_sub = np.ceil(rho[:, 0]).astype(int)
    step = (dt / n_sub)[:, None] * rho
    nxt = z + step * zdot
    for k in range(1, int(n_sub.max())):
        rows = n_sub > k
        nxt[rows] = nxt[rows] + step[rows] * velocity(nxt[rows])
    return nxt, rho * zdot


class TimedRun:
    """One rollout under a time law: each start's reference ``V0`` and the nominal reproduction.

    Args:
        law: the time law.
        velocity: ``f`` on goal-centred states (n, d) -> (n, d).
        metric: the field's constant metric M.
        z0: the goal-centred starts, shape (p, d).
        dt: the rollout's step [s].
        duration: the law's duration for this rollout [s] (default the law's).
    """

    def __init__(self, law: TimeLaw, velocity: CentredVelocity, metric: np.ndarray, z0: np.ndarray, dt: float, duration: float | None = None) -> None:
        self._law = law
        self._metric = metric
        self._dt = float(dt)
        self.duration = law.duration if duration is None else float(duration)
        self._v_start = self._lyapunov(z0)
        self._v_bound = COUPLING_BOUND * self._v_start
        self._coupled = law.coupled
        if self._coupled:
            # the demonstrations' reproductions, extended as the rollout asks (it may stop early)
            self._velocity = velocity
            self._paths = [np.array(law.nominal_starts)]
            self._paths_v_start = self._lyapunov(self._paths[0])
            self._steps = int(np.ceil(law.end * self.duration / self._dt))  # the last step the coupling acts at
            self._weights = self._blend(z0)

    def _lyapunov(self, z: np.ndarray) -> np.ndarray:
        return quadratic(z, self._metric, z)

    def _blend(self, z0: np.ndarray) -> np.ndarray:
        """Each start's weights on the demonstrations' starts, shape (p, m): ~ 1 / |z0 - s_i|_M^2."""
        starts = self._law.nominal_starts
        offset = z0[:, None, :] - starts[None, :, :]
        distance = np.einsum("pmi,ij,pmj->pm", offset, self._metric, offset)
        at_start = distance <= 1e-24 * np.max(self._lyapunov(starts))
        with np.errstate(divide="ignore"):
            weights = np.where(at_start.any(axis=1, keepdims=True), at_start, 1.0 / distance)
        return weights / weights.sum(axis=1, keepdims=True)

    def nominal(self, i: int) -> np.ndarray | None:
        """p at step ``i`` for each start, shape (p, d); None where the coupling does not act."""
        if not self._coupled or i > self._steps:
            return None
        law, dt = self._law, self._dt
        while len(self._paths) <= i:
            k = len(self._paths) - 1
            z = self._paths[-1]
            self._paths.append(timed_step(law, self._velocity, self._metric, z, self._velocity(z), k * dt, dt,
                                          self._paths_v_start, self.duration)[0])  # fmt: skip
        return self._weights @ self._paths[i]

    def prepare(self) -> None:
        """Compute the nominal reproduction to the coupling's last step now (``nominal`` extends it as asked).

        For a control tick (:class:`cdsp.primitives.rollout.Stepper`): the same numbers, computed
        before the first tick instead of one step per tick.
        """
        if self._coupled:
            self.nominal(self._steps)

    def running(self, i: int) -> bool:
        """Whether the law acts at step ``i`` (afterwards the field alone: ``rho = 1``)."""
        return i * self._dt < self.duration

    def restart(self, i: int, z: np.ndarray) -> None:
        """A push or a goal change at step ``i``: the law goes on from ``z``, uncoupled."""
        self._v_start = self._law.restart(i * self._dt, self._lyapunov(z), self.duration)
        self._coupled = False

    def step(self, velocity: CentredVelocity, z: np.ndarray, zdot: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Step ``i`` from ``z`` with ``zdot = f(z)``: the next states and the velocity at ``z``."""
        law, dt, t = self._law, self._dt, i * self._dt
        nxt, v = timed_step(law, velocity, self._metric, z, zdot, t, dt, self._v_start, self.duration)
        target = self.nominal(i + 1)
        if target is not None:
            # Shrink the target towards the goal where it lies above max(V(nxt), bound): with V
            # convex, the pull then ends at most there.
            v_next, v_target = self._lyapunov(nxt), self._lyapunov(target)
            allowed = np.maximum(v_next, self._v_bound)
            with np.errstate(divide="ignore", invalid="ignore"):
                shrink = np.sqrt(np.where(v_target > allowed, allowed / v_target, 1.0))
            gain = law.coupling / self.duration * min(1.0, t / (law.coupling_ramp * self.duration))
            pull = -np.expm1(-gain * dt) * (shrink[:, None] * target - nxt)
            nxt, v = nxt + pull, v + pull / dt
        return nxt, v


def lyapunov(field: PositionPrimitive, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``V = z^T M z`` and ``dV/dt = 2 z^T M zdot`` under ``field`` at goal-centred states ``x`` (n, d).

    ``z`` is the scaled state of the field; the units cancel in the time law's ratios.

    Raises:
        ParameterError: the field is not certified with a constant metric.
    """
    metric = constant_metric(field)
    v = quadratic(x, metric, x)
    rate = 2.0 * quadratic(x, metric, field.velocity(x + field.goal))
    return v, rate


def constant_metric(field: PositionPrimitive) -> np.ndarray:
    """The metric M of a field certified with one (a time law needs it).

    Raises:
        ParameterError: the field carries no constant-metric certificate.
    """
    if not isinstance(field.certificate, ConstantMetricCertificate):
        raise ParameterError(
            "a time law needs a field certified with a constant metric (method 'cdsp' or 'seds'), "
            f"got method {field.method!r}"
        )
    return field.metric
