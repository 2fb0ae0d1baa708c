"""Learned position primitives: the dynamical system, its rollouts, goal changes and pushes."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates import checks as certificate
from cdsp.certificates.contraction import lmi_max_eigenvalue
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import ParameterError, RolloutError
from cdsp.io import to_jsonable
from cdsp.timing.time_law import TimedRun, TimeLaw, checked_time_law

#: Methods a position primitive can come from; which carry a contraction certificate.
METHODS = ("cdsp", "seds", "gmr")
CERTIFIED_METHODS = ("cdsp", "seds")

#: A rollout is refused with a step this many times the field's explicit-Euler step limit or more
#: (it would take that many sub-steps per step).
MAX_SUBSTEPS = 10_000
#: A certified rollout whose distance to the goal exceeds this many times its reference (the
#: start's distance, the length scale L, the distance after a push or goal change) has diverged.
#: A certified field can take a Euclidean distance up by at most sqrt(cond M) <= 3.2e4 (the
#: metric floor of :mod:`cdsp.certificates.checks`), and at most 2x more while a coupled time law pulls.
DIVERGENCE_FACTOR = 1e6


_readonly = readonly_copy


@dataclasses.dataclass(frozen=True, eq=False)
class Rollout:
    """A reproduction: states at ``t`` (explicit Euler).

    Attributes:
        t: shape (m,) [s], starting at 0.
        x: shape (m, d), or (m, p, d) when p starts were rolled out together.
        goal: shape (m, d): the goal in force at each step (changes with ``goal_changes``).
        converged: whether the final state (every final state) is within ``tol`` of its goal.
        tol: the tolerance used for ``converged``.
        velocity: the velocity at each state, like ``x`` (with a time law: ``rho f(x)``);
            None where a rollout does not record it.
    """

    t: np.ndarray
    x: np.ndarray
    goal: np.ndarray
    converged: bool
    tol: float
    velocity: np.ndarray | None = None

    @property
    def final_distance(self) -> float:
        """Largest distance of a final state to the final goal."""
        return float(np.linalg.norm(self.x[-1] - self.goal[-1], axis=-1).max())


class PositionPrimitive:
    """``xdot = f(x) = sum_k h_k(z) (A_k z + b_k) L / T`` with ``z = (x - goal) / L``.

    The mixture and the matrices live in the goal-centred frame scaled by a length ``L`` and
    a time ``T`` (the demonstrations' mean duration); ``gamma`` is the contraction rate in
    that scaled time. For ``cdsp`` and ``seds`` ``b_k = 0`` (the equilibrium is the goal) and
    ``A_k^T M + M A_k + gamma M < 0`` holds for every k, so from any start
    ``|x(t) - goal|_M <= exp(-gamma t / (2 T)) |x(0) - goal|_M``. The constructor runs the whole
    certificate check of :mod:`cdsp.certificates.checks` (M positive definite, gamma > 0, finite numbers,
    the LMIs, ...) and raises :class:`~cdsp.exceptions.CertificateError` when a condition fails,
    so a fitted and a loaded model pass the same check. ``gmr`` models carry no guarantee
    (their numbers must still be finite) and are never :attr:`certified`.

    Changing the goal translates the whole field (``f_new(x) = f(x - new + old)``), which
    keeps the certificate. Instances are immutable; :meth:`with_goal` returns a new one.

    Args:
        goal: shape (d,) [data units].
        length_scale: L [data units].
        time_scale: T [s].
        mixture: responsibilities over z.
        a: shape (K, d, d) in scaled units.
        b: shape (K, d) in scaled units (zeros for certified methods).
        metric: shape (d, d), the contraction metric M (None for gmr).
        gamma: contraction rate in scaled time (None for gmr).
        method: one of :data:`METHODS`.
        info: what produced the model (solver status, iterations, times, hyper-parameters).
        time_law: the demonstrations' timing for rollouts (:mod:`cdsp.timing.time_law`; constant-metric
            methods only), None for the field's own speed.
    """

    #: Methods this class accepts, and those that need a constant metric (subclasses override).
    _methods: tuple[str, ...] = METHODS
    _metric_methods: tuple[str, ...] = CERTIFIED_METHODS

    def __init__(
        self,
        *,
        goal: np.ndarray,
        length_scale: float,
        time_scale: float,
        mixture: GaussianMixture,
        a: np.ndarray,
        b: np.ndarray | None = None,
        metric: np.ndarray | None = None,
        gamma: float | None = None,
        method: str = "cdsp",
        info: Mapping[str, Any] | None = None,
        time_law: TimeLaw | None = None,
    ) -> None:
        if method not in self._methods:
            raise ParameterError(f"method must be one of {self._methods}, got {method!r}")
        self._goal = _readonly(goal)
        d = self._goal.shape[0]
        k = mixture.n_components
        self._a = _readonly(a)
        self._b = _readonly(np.zeros((k, d)) if b is None else b)
        if self._a.shape != (k, d, d) or self._b.shape != (k, d) or mixture.dim != d:
            raise ParameterError(
                f"inconsistent primitive: goal {self._goal.shape}, mixture dim {mixture.dim} with "
                f"{k} components, a {self._a.shape}, b {self._b.shape}"
            )
        if not (length_scale > 0 and time_scale > 0):
            raise ParameterError(f"scales must be positive, got L={length_scale}, T={time_scale}")
        if method in self._metric_methods and (metric is None or gamma is None):
            raise ParameterError(f"a {method} primitive needs a metric and a rate gamma")
        self._metric = None if metric is None else _readonly(metric)
        self._gamma = None if gamma is None else float(gamma)
        self._length = float(length_scale)
        self._time = float(time_scale)
        self._mixture = mixture
        self._method = method
        self._info = dict(info or {})
        if method in self._metric_methods:
            self._certificate = certificate.check_constant_metric(self)
        elif method == "gmr":
            if gamma is not None and not np.isfinite(self._gamma):
                raise ParameterError(f"gamma must be finite, got {gamma!r}")
            if self._metric is not None:
                certificate.finite_array(self._metric, "metric")
            self._certificate = certificate.uncertified(self)
        else:  # a subclass checks its own certificate once its parts are set
            self._certificate = None
        self._euler_limit = self._time * certificate.euler_step_limit(
            self._a, self._metric if method in self._metric_methods else None)  # fmt: skip
        self._time_law = checked_time_law(time_law, self)

    # --- read-only views -------------------------------------------------------------
    @property
    def goal(self) -> np.ndarray:
        return self._goal

    @property
    def dim(self) -> int:
        return int(self._goal.shape[0])

    @property
    def n_components(self) -> int:
        return self._mixture.n_components

    @property
    def method(self) -> str:
        return self._method

    @property
    def mixture(self) -> GaussianMixture:
        return self._mixture

    @property
    def a(self) -> np.ndarray:
        return self._a

    @property
    def b(self) -> np.ndarray:
        return self._b

    @property
    def metric(self) -> np.ndarray | None:
        return self._metric

    @property
    def gamma(self) -> float | None:
        """Contraction rate in the scaled time tau = t / T (None for gmr)."""
        return self._gamma

    @property
    def rate(self) -> float | None:
        """Contraction rate in seconds: gamma / T [1/s] (None for gmr)."""
        return None if self._gamma is None else self._gamma / self._time

    @property
    def length_scale(self) -> float:
        return self._length

    @property
    def time_scale(self) -> float:
        return self._time

    @property
    def info(self) -> dict[str, Any]:
        """What produced the model (a copy)."""
        return dict(self._info)

    @property
    def certified(self) -> bool:
        """Whether the certificate check of :mod:`cdsp.certificates.checks` passed (False for gmr)."""
        return bool(self._certificate is not None and self._certificate.certified)

    @property
    def certificate(self) -> certificate.Certificate | None:
        """What the certificate check found (:class:`cdsp.certificates.checks.Certificate`)."""
        return self._certificate

    @property
    def euler_dt_limit(self) -> float:
        """The largest explicit-Euler step [s] a rollout takes (:func:`cdsp.certificates.checks.euler_step_limit`).

        A rollout with a larger ``dt`` splits each step into ``ceil(dt / limit)`` sub-steps.
        """
        return self._euler_limit

    def substeps(self, dt: float) -> int:
        """Euler sub-steps per rollout step of ``dt`` [s]: ``ceil(dt / euler_dt_limit)``.

        Raises:
            ParameterError: ``dt`` is :data:`MAX_SUBSTEPS` times the limit or more.
        """
        limit = self._euler_limit
        if limit == np.inf:
            return 1
        ratio = dt / limit if limit > 0 else np.inf
        n = max(1, int(np.ceil(ratio * (1.0 - 1e-12)))) if ratio <= MAX_SUBSTEPS else MAX_SUBSTEPS + 1
        if n > MAX_SUBSTEPS:
            raise ParameterError(
                f"dt = {dt:g} s is {ratio:.3g} times this field's explicit-Euler step limit {limit:.3g} s "
                f"(more than {MAX_SUBSTEPS} sub-steps per step); use a dt of at most {MAX_SUBSTEPS * limit:.3g} s"
            )
        return n

    @property
    def time_law(self) -> TimeLaw | None:
        """The timing rollouts follow (None: the field's own speed)."""
        return self._time_law

    def lmi_max_eig(self) -> float | None:
        """Largest eigenvalue of ``A_k^T M + M A_k + gamma M`` over k (None for gmr)."""
        if not self.certified:
            return None
        return lmi_max_eigenvalue(self._a, self._metric, self._gamma)

    def with_goal(self, goal: np.ndarray) -> PositionPrimitive:
        """The same primitive, translated to a new goal."""
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != self._goal.shape or not np.all(np.isfinite(goal)):
            raise ParameterError(f"expected a finite goal of shape {self._goal.shape}, got {goal.shape}")
        return self._copy(goal=goal)

    def with_time_law(self, time_law: TimeLaw | None) -> PositionPrimitive:
        """The same field whose rollouts follow ``time_law`` (None: the field's own speed)."""
        if time_law is self._time_law:
            return self
        return self._copy(time_law=checked_time_law(time_law, self))  # a clear error before _copy's

    def without_time_law(self) -> PositionPrimitive:
        """The same field whose rollouts move at its own speed."""
        return self.with_time_law(None)

    def _copy(self, *, goal: np.ndarray | None = None, time_law: Any = ...) -> PositionPrimitive:
        """The same primitive with a new (checked) goal or time law.

        Neither changes the certificate, which lives in goal-centred scaled coordinates, so the
        checked parts are shared rather than checked again.
        """
        out = copy.copy(self)
        if goal is not None:
            out._goal = _readonly(goal)
        if time_law is not ...:
            out._time_law = time_law
        return out

    # --- evaluation ------------------------------------------------------------------
    def _check_states(self, x: Any, name: str = "x") -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (self.dim,) or x.ndim not in (1, 2):
            raise ParameterError(f"expected {name} of shape ({self.dim},) or (n, {self.dim}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"{name} contains NaN or inf")
        return x

    def _velocity(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        z = (x - goal) / self._length
        h = self._mixture.responsibilities(z)
        zdot = np.einsum("nk,kij,nj->ni", h, self._a, z) + h @ self._b
        return zdot * (self._length / self._time)

    def velocity(self, x: Any) -> np.ndarray:
        """f(x) [data units / s].

        Args:
            x: shape (d,) or (n, d).

        Returns:
            the same shape as ``x``.
        """
        x = self._check_states(x)
        out = self._velocity(np.atleast_2d(x), self._goal)
        return out[0] if x.ndim == 1 else out

    def rollout(
        self,
        x0: Any,
        dt: float,
        n_steps: int | None = None,
        *,
        until_converged: bool = False,
        tol: float | None = None,
        max_steps: int = 200_000,
        goal_changes: Mapping[int, Any] | None = None,
        pushes: Mapping[int, Any] | None = None,
        duration: float | None = None,
    ) -> Rollout:
        """Reproduce from ``x0`` by explicit Euler, ``x_{i+1} = x_i + dt f(x_i)``.

        A ``dt`` above :attr:`euler_dt_limit` is split into :meth:`substeps` equal Euler steps
        (the result keeps the requested ``dt``); under the limit every step of a certified
        constant-metric field shrinks the generalised distance ``|x - goal|_M``.

        With a :attr:`time_law` the step is ``rho f(x)`` (split into ``ceil(rho)`` Euler steps
        where ``rho > 1``) for the law's duration, then ``f(x)``; a coupled law also pulls
        towards the nominal reproduction until its end or the first push or goal change
        (:mod:`cdsp.timing.time_law`; ``velocity`` includes the pull).

        Args:
            x0: shape (d,), or (p, d) to roll out p starts together.
            dt: step [s].
            n_steps: number of steps (the result has n_steps + 1 states). Needed unless
                ``until_converged``.
            until_converged: stop as soon as every state is within ``tol`` of the goal (or
                after ``n_steps`` / ``max_steps``).
            tol: convergence tolerance [data units]; default 1e-6 L.
            max_steps: cap for ``until_converged`` without ``n_steps``.
            goal_changes: {step: new goal}: the goal in force from that step on (the field is
                translated; no re-planning).
            pushes: {step: displacement}: added to the state at that step (a push).
            duration: the time law's duration for this rollout [s] (default the
                demonstrations' mean); ignored without a time law.

        Returns:
            The :class:`Rollout`.

        Raises:
            ParameterError: bad arguments, or a ``dt`` beyond :data:`MAX_SUBSTEPS` times the limit.
            RolloutError: a certified field's rollout diverged (non-finite, or farther than
                :data:`DIVERGENCE_FACTOR` times its reference distance from the goal).
        """
        x = self._check_states(x0, "x0").copy()
        if not (np.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be a positive number of seconds, got {dt}")
        n_sub = self.substeps(dt)
        if n_steps is None and not until_converged:
            raise ParameterError("give n_steps, or until_converged=True")
        steps = int(max_steps if n_steps is None else n_steps)
        if steps < 0:
            raise ParameterError(f"n_steps must be >= 0, got {n_steps}")
        tol = 1e-6 * self._length if tol is None else float(tol)
        goal_changes = {int(k): np.asarray(v, dtype=np.float64) for k, v in (goal_changes or {}).items()}
        pushes = {int(k): np.asarray(v, dtype=np.float64) for k, v in (pushes or {}).items()}
        for name, events in (("goal_changes", goal_changes), ("pushes", pushes)):
            for step, value in events.items():
                if value.shape != (self.dim,) or not np.all(np.isfinite(value)):
                    raise ParameterError(f"{name}[{step}] must be a finite vector of shape ({self.dim},), got {value.shape}")
        if duration is not None and not (np.isfinite(duration) and duration > 0):
            raise ParameterError(f"duration must be a positive number of seconds, got {duration}")
        last_event = max((*goal_changes, *pushes), default=-1)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        # Every update below makes a new array (never in place), so the lists can hold references.
        goal = self._goal
        timed = None if self._time_law is None else TimedRun(self._time_law, self._centred_velocity(goal), self._metric, x - goal,
                                                             dt / n_sub, duration)  # fmt: skip
        reference = np.maximum(np.linalg.norm(x - goal, axis=1), self._length)
        states = [x]
        goals = [goal]
        velocities = []
        i = 0
        while i < steps:
            if i in goal_changes:
                goal = goal_changes[i]
                goals[-1] = goal
            if i in pushes:
                x = x + pushes[i]
                states[-1] = x
            if i in goal_changes or i in pushes:
                reference = np.maximum(reference, np.linalg.norm(x - goal, axis=1))
                if timed is not None:  # go on with the law from here
                    timed.restart(i * n_sub, x - goal)
            if until_converged and i > last_event and np.linalg.norm(x - goal, axis=1).max() <= tol:
                break
            v, x = self._step(x, goal, i, dt, timed, n_sub)
            velocities.append(v)
            if diverged(x, goal, reference, self.certified, i + 1, "x"):
                break  # an uncertified (gmr) field can diverge: stop, report not converged
            states.append(x)
            goals.append(goal)
            i += 1
        if len(velocities) < len(states):  # the last state: its velocity without taking the step
            with np.errstate(over="ignore", invalid="ignore"):
                velocities.append(self._step(states[-1], goals[-1], len(states) - 1, dt, timed, n_sub, first_only=True)[0])
        xs = np.array(states)
        vs = np.array(velocities)
        converged = bool(np.all(np.isfinite(xs[-1])) and np.linalg.norm(xs[-1] - goals[-1], axis=1).max() <= tol)
        t = dt * np.arange(len(xs))
        return Rollout(
            t=_readonly(t),
            x=_readonly(xs[:, 0] if single else xs),
            goal=_readonly(np.array(goals)),
            converged=converged,
            tol=tol,
            velocity=_readonly(vs[:, 0] if single else vs),
        )

    def _centred_velocity(self, goal: np.ndarray) -> Any:
        """``f`` on goal-centred states, for the time law."""
        return lambda z: self._velocity(z + goal, goal)

    def _step(self, x: np.ndarray, goal: np.ndarray, i: int, dt: float, timed: TimedRun | None, n_sub: int = 1,
              first_only: bool = False) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """The velocity at ``x`` and the next states at step ``i``: ``n_sub`` Euler steps of ``f`` or,
        while the time law runs, of its step (the law counts sub-steps: it was built with ``dt / n_sub``)."""
        first = None
        for j in range(i * n_sub, (i + 1) * n_sub):
            v = self._velocity(x, goal)
            if timed is None or not timed.running(j) or not np.all(np.isfinite(v)):
                x = x + (dt / n_sub) * v
            else:
                z, v = timed.step(self._centred_velocity(goal), x - goal, v, j)
                x = z + goal
            if first is None:
                first = v
                if first_only:
                    break
        return first, x

    # --- serialisation ---------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (lists of floats); see :func:`cdsp.io.save`."""
        return {
            "method": self._method,
            "goal": self._goal.tolist(),
            "length_scale": self._length,
            "time_scale": self._time,
            "mixture": self._mixture.to_dict(),
            "a": self._a.tolist(),
            "b": self._b.tolist(),
            "metric": None if self._metric is None else self._metric.tolist(),
            "gamma": self._gamma,
            "info": to_jsonable(self._info, "info"),
            **({} if self._time_law is None else {"time_law": self._time_law.to_dict()}),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PositionPrimitive:
        """Inverse of :meth:`to_dict`; the constructor re-checks the whole certificate."""
        return cls(
            goal=np.asarray(data["goal"], dtype=np.float64),
            length_scale=float(data["length_scale"]),
            time_scale=float(data["time_scale"]),
            mixture=GaussianMixture.from_dict(data["mixture"]),
            a=np.asarray(data["a"], dtype=np.float64),
            b=np.asarray(data["b"], dtype=np.float64),
            metric=None if data.get("metric") is None else np.asarray(data["metric"], dtype=np.float64),
            gamma=data.get("gamma"),
            method=str(data["method"]),
            info=data.get("info") or {},
            time_law=None if data.get("time_law") is None else TimeLaw.from_dict(data["time_law"]),
        )

    def __repr__(self) -> str:
        worst = self.lmi_max_eig()
        cert = "uncertified" if worst is None else f"lmi_max_eig={worst:.3g}"
        timing = "" if self._time_law is None else f", time_law={self._time_law!r}"
        return f"PositionPrimitive(method={self._method!r}, dim={self.dim}, K={self.n_components}, goal={self._goal.tolist()}, {cert}{timing})"


def diverged(x: np.ndarray, goal: np.ndarray, reference: np.ndarray, certified: bool, step: int, name: str) -> bool:
    """Whether states ``x`` (p, d) have diverged: non-finite, or beyond :data:`DIVERGENCE_FACTOR` x ``reference``.

    Raises:
        RolloutError: they have, and the field is certified (an uncertified field's rollout stops).
    """
    # largest coordinate against the reference distance: cheap at every step, no overflow, NaN fails
    if np.all(np.abs(x - goal).max(axis=1) <= DIVERGENCE_FACTOR * reference):
        return False
    if certified:
        with np.errstate(over="ignore", invalid="ignore"):
            distance = np.linalg.norm(x - goal, axis=1)
        start = int(np.argmax(np.where(np.isfinite(distance), distance / reference, np.inf)))
        raise RolloutError(
            f"the rollout diverged at step {step}: |{name} - goal| = {distance[start]:.3g}"
            f"{f' (start {start})' if len(x) > 1 else ''}, more than {DIVERGENCE_FACTOR:g} times its reference "
            f"{reference[start]:.3g} (the start's distance or the length scale); a certified field cannot do "
            "this inside its certificate, so the model or the start is outside what was certified",
            step=step,
        )
    return True
