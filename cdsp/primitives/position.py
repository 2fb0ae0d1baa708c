"""Learned position primitives: the dynamical system, its rollouts, goal changes and pushes."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates import euler
from cdsp.certificates.checker import FieldCertificate, certify
from cdsp.certificates.constant_metric import ConstantMetricCertificate
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import ParameterError
from cdsp.io import to_jsonable
from cdsp.primitives.rollout import (
    Schedule,
    Stepper,
    Track,
    check_schedule,
    checked_events,
    run,
    step_schedule,
)
from cdsp.primitives.timed import TimeLawHolder, checked_time_law
from cdsp.spaces.euclidean import EuclideanSpace
from cdsp.timing.time_law import TimeLaw

#: Methods a position primitive can come from; which carry a contraction certificate.
METHODS = ("cdsp", "cdsp-traj", "seds", "gmr")
CERTIFIED_METHODS = ("cdsp", "cdsp-traj", "seds")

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


class PositionPrimitive(TimeLawHolder):
    """``xdot = f(x) = sum_k h_k(z) (A_k z + b_k) L / T`` with ``z = (x - goal) / L``.

    The mixture and the matrices live in the goal-centred frame scaled by a length ``L`` and
    a time ``T`` (the demonstrations' mean duration); ``gamma`` is the contraction rate in
    that scaled time. For ``cdsp`` and ``seds`` ``b_k = 0`` (the equilibrium is the goal) and
    ``A_k^T M + M A_k + gamma M < 0`` holds for every k, so from any start
    ``|x(t) - goal|_M <= exp(-gamma t / (2 T)) |x(0) - goal|_M``. The constructor runs the whole
    certificate check of :func:`cdsp.certificates.checker.certify` (M positive definite, gamma > 0, finite numbers,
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

    #: The model-file kind (:mod:`cdsp.io`).
    kind = "position"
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
        self._set_field(goal=goal, length_scale=length_scale, time_scale=time_scale, mixture=mixture, a=a, b=b,
                        metric=metric, gamma=gamma, method=method, info=info)  # fmt: skip
        self._certify(time_law)

    def _set_field(self, *, goal: np.ndarray, length_scale: float, time_scale: float, mixture: GaussianMixture,
                   a: np.ndarray, b: np.ndarray | None, metric: np.ndarray | None, gamma: float | None, method: str,
                   info: Mapping[str, Any] | None) -> None:  # fmt: skip
        """Store the field's numbers, checking their shapes (the certificate comes in :meth:`_certify`)."""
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
        self._chart = EuclideanSpace(d)

    def _certify(self, time_law: TimeLaw | None) -> None:
        """Run the certificate check (:func:`cdsp.certificates.checker.certify`), then set what depends on it."""
        self._certificate = certify(self)
        constant = self._certificate.metric if isinstance(self._certificate, ConstantMetricCertificate) else None
        self._euler_limit = self._time * euler.euler_step_limit(self._a, None if constant is None else self._metric)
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
        """Whether the certificate check passed (:func:`cdsp.certificates.checker.certify`; False for gmr)."""
        return self._certificate is not None

    @property
    def certificate(self) -> FieldCertificate | None:
        """What the certificate check verified (:class:`~cdsp.certificates.constant_metric.ConstantMetricCertificate`,
        :class:`~cdsp.certificates.pointwise.PointwiseCertificate`); None for gmr."""
        return self._certificate

    @property
    def certified_margin(self) -> float | None:
        """The largest eigenvalue of the verified condition (negative: contracting); None for gmr.

        For a constant metric the LMIs' ``A_k^T M + M A_k + gamma M`` over k; for a state-dependent
        metric the pointwise ``J^T M + M J + Mdot + gamma M`` over the check grid.
        """
        return None if self._certificate is None else self._certificate.margin

    @property
    def euler_dt_limit(self) -> float:
        """The largest explicit-Euler step [s] a rollout takes (:func:`cdsp.certificates.euler.euler_step_limit`).

        A rollout with a larger ``dt`` splits each step into ``ceil(dt / limit)`` sub-steps.
        """
        return self._euler_limit

    def substeps(self, dt: float) -> int:
        """Euler sub-steps per rollout step of ``dt`` [s]: ``ceil(dt / euler_dt_limit)``.

        Raises:
            ParameterError: ``dt`` is :data:`cdsp.certificates.euler.MAX_SUBSTEPS` times the limit or more.
        """
        return euler.substeps(dt, self._euler_limit)

    def with_goal(self, goal: np.ndarray) -> PositionPrimitive:
        """The same primitive, translated to a new goal.

        Raises:
            ParameterError: not one finite goal of the field's dimension.
        """
        return self._copy(goal=self._chart.check_goal(goal, "goal"))

    def _timed_field(self) -> PositionPrimitive:
        return self

    def _with_checked_time_law(self, time_law: TimeLaw | None) -> PositionPrimitive:
        return self._copy(time_law=time_law)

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
    def field_velocity(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """f translated to ``goal``, at states ``x`` of shape (n, d), unchecked (the rollout loop's evaluation)."""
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

        Raises:
            ParameterError: another shape, or NaN/inf.
        """
        x = self._chart.check_states(x, "x")
        out = self.field_velocity(np.atleast_2d(x), self._goal)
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
        """Reproduce from ``x0`` by explicit Euler, ``x_{i+1} = x_i + dt f(x_i)`` (:mod:`cdsp.primitives.rollout`).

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
            ParameterError: bad arguments, or a ``dt`` beyond :data:`cdsp.certificates.euler.MAX_SUBSTEPS`
                times the limit.
            RolloutError: a certified field's rollout diverged (non-finite, or farther than
                :data:`cdsp.primitives.rollout.DIVERGENCE_FACTOR` times its reference distance from the goal).
        """
        schedule = check_schedule(dt, n_steps, until_converged, max_steps, duration)
        track = self._track(x0, "x0", schedule, tol, goal_changes, pushes)
        run([track], schedule)
        return self._result(track)

    def stepper(self, x0: Any, dt: float, *, duration: float | None = None) -> Stepper:
        """This primitive's rollout from ``x0`` (d,), one step per call: what a robot's control tick runs.

        ``stepper.advance(x)`` is the rollout's step from a measured state ``x`` (time law and
        sub-steps included), ``stepper.restart(x, goal)`` a push or a goal change
        (:class:`cdsp.primitives.rollout.Stepper`). ``dt`` and ``duration`` are :meth:`rollout`'s.

        Raises:
            ParameterError: bad ``x0``, ``dt`` or ``duration``.
        """
        return Stepper(self._track(x0, "x0", step_schedule(dt, duration), None, None, None))

    def _track(self, starts: Any, name: str, schedule: Schedule, tol: float | None, goal_changes: Mapping[int, Any] | None,
               pushes: Mapping[int, Any] | None) -> Track:  # fmt: skip
        """The rollout loop's track from ``starts`` (called ``name`` in messages); checks them and the events."""
        return Track(field=self, chart=self._chart, starts=self._chart.check_states(starts, name), goal=self._goal,
                     goal_changes=checked_events(goal_changes, self._chart.check_goal, "goal_changes"),
                     pushes=checked_events(pushes, self._chart.check_push, "pushes"),
                     tol=1e-6 * self._length if tol is None else float(tol), time_law=self._time_law,
                     certified=self.certified, schedule=schedule)  # fmt: skip

    def _result(self, track: Track) -> Rollout:
        """The :class:`Rollout` of a finished track."""
        xs = np.array(track.states)
        vs = np.array(track.velocities)
        single = track.single
        return Rollout(
            t=_readonly(track.dt * np.arange(len(xs))),
            x=_readonly(xs[:, 0] if single else xs),
            goal=_readonly(np.array(track.goals)),
            converged=track.converged(xs[-1]),
            tol=track.tol,
            velocity=_readonly(vs[:, 0] if single else vs),
        )

    # --- serialisation ---------------------------------------------------------------
    def _field_dict(self) -> dict[str, Any]:
        """The entries every position primitive's file starts with: method, goal, scales, mixture, A_k."""
        return {
            "method": self._method,
            "goal": self._goal.tolist(),
            "length_scale": self._length,
            "time_scale": self._time,
            "mixture": self._mixture.to_dict(),
            "a": self._a.tolist(),
        }

    @staticmethod
    def _field_arguments(data: Mapping[str, Any]) -> dict[str, Any]:
        """The constructor arguments of :meth:`_field_dict`'s entries (and ``info``)."""
        return {
            "goal": np.asarray(data["goal"], dtype=np.float64),
            "length_scale": float(data["length_scale"]),
            "time_scale": float(data["time_scale"]),
            "mixture": GaussianMixture.from_dict(data["mixture"]),
            "a": np.asarray(data["a"], dtype=np.float64),
            "method": str(data["method"]),
            "info": data.get("info") or {},
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (lists of floats); see :func:`cdsp.io.save`."""
        return {
            **self._field_dict(),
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
            **cls._field_arguments(data),
            b=np.asarray(data["b"], dtype=np.float64),
            metric=None if data.get("metric") is None else np.asarray(data["metric"], dtype=np.float64),
            gamma=data.get("gamma"),
            time_law=None if data.get("time_law") is None else TimeLaw.from_dict(data["time_law"]),
        )

    def __repr__(self) -> str:
        worst = self.certified_margin
        cert = "uncertified" if worst is None else f"lmi_max_eig={worst:.3g}"
        timing = "" if self._time_law is None else f", time_law={self._time_law!r}"
        return f"PositionPrimitive(method={self._method!r}, dim={self.dim}, K={self.n_components}, goal={self._goal.tolist()}, {cert}{timing})"
