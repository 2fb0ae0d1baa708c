"""Position primitives that contract in learned coordinates (method ``cdsp-warp``).

The field is ``xdot = J_phi(z)^-1 f(y)``: ``phi`` a diffeomorphism of R^d (:class:`~cdsp.data.warp.GaussianWarp`)
on ``z = (x - goal) / L``, ``y = goal + L (phi(z) - phi(0))`` the latent coordinates, and ``f`` a
certified constant-metric :class:`~cdsp.primitives.position.PositionPrimitive` (a plain ``cdsp`` fit in
those coordinates). In ``y`` the motion is ``f``'s, so ``|y - goal|_M`` decays like
``exp(-gamma t / (2 T))`` from every start: the field contracts in ``J_phi^T M J_phi`` everywhere and
every start reaches the goal (docs/certified_accuracy.md). The constructor checks both parts
(:mod:`cdsp.certificates.warp`), on fit and on load alike.

Rollouts run the latent field by explicit Euler in ``y`` under its step limit, which shrinks
``|y - goal|_M`` at every step, and map the states back with ``phi^-1`` (:mod:`cdsp.spaces.warped`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates.constant_metric import ConstantMetricCertificate
from cdsp.certificates.numbers import refused
from cdsp.certificates.warp import WarpedCertificate, check_warp
from cdsp.data.warp import GaussianWarp
from cdsp.exceptions import ParameterError
from cdsp.io import register_kind, to_jsonable
from cdsp.primitives.position import PositionPrimitive, Rollout
from cdsp.primitives.rollout import Track, check_schedule, checked_events, run
from cdsp.spaces.warped import WarpedSpace

#: Model-file kind of :class:`WarpedPrimitive` (see :func:`cdsp.io.register_kind`).
KIND = "position-warp"


class WarpedPrimitive:
    """``xdot = J_phi(z)^-1 f(goal + L (phi(z) - phi(0)))``, ``z = (x - goal) / L``: certified in warped coordinates.

    Args:
        latent: ``f``, a certified constant-metric position primitive (``cdsp`` or ``seds``) without
            a time law; its goal, L and T are the primitive's.
        warp: ``phi``, of the latent field's dimension.
        info: what produced the model.

    Raises:
        ParameterError: a latent field of another type or dimension.
        CertificateError: the latent field carries no constant-metric certificate, or a warp
            step fails its check (:func:`cdsp.certificates.warp.check_warp`).
    """

    kind = KIND

    def __init__(self, *, latent: PositionPrimitive, warp: GaussianWarp, info: Mapping[str, Any] | None = None) -> None:
        if type(latent) is not PositionPrimitive:
            raise ParameterError(f"the latent field of a warped primitive must be a PositionPrimitive, got {latent!r}")
        if not isinstance(warp, GaussianWarp) or warp.dim != latent.dim:
            raise ParameterError(f"expected a GaussianWarp of dimension {latent.dim}, got {warp!r}")
        self._info = dict(info or {})
        if not isinstance(latent.certificate, ConstantMetricCertificate):
            raise refused("latent field certified", f"the latent field ({latent.method}) carries no constant-metric "
                          "certificate", self._info)  # fmt: skip
        if latent.time_law is not None:
            raise ParameterError("the latent field of a warped primitive must have no time law")
        margin = check_warp(warp, self._info)
        self._latent, self._warp = latent, warp
        self._certificate = WarpedCertificate(latent.certificate, margin, warp.n_steps)
        self._chart = WarpedSpace(warp, latent.length_scale)

    # --- read-only views -----------------------------------------------------------------
    @property
    def latent(self) -> PositionPrimitive:
        """``f``, the certified field in the latent coordinates ``y``."""
        return self._latent

    @property
    def warp(self) -> GaussianWarp:
        """``phi``, on ``z = (x - goal) / L``."""
        return self._warp

    @property
    def goal(self) -> np.ndarray:
        return self._latent.goal

    @property
    def dim(self) -> int:
        return self._latent.dim

    @property
    def method(self) -> str:
        return "cdsp-warp"

    @property
    def n_components(self) -> int:
        """K of the latent field's mixture."""
        return self._latent.n_components

    @property
    def gamma(self) -> float:
        """The contraction rate in scaled time tau = t / T (the latent field's)."""
        return self._latent.gamma

    @property
    def rate(self) -> float:
        """The contraction rate in seconds: gamma / T [1/s]."""
        return self._latent.rate

    @property
    def length_scale(self) -> float:
        return self._latent.length_scale

    @property
    def time_scale(self) -> float:
        return self._latent.time_scale

    @property
    def metric(self) -> np.ndarray:
        """M, the latent field's constant metric (on the latent coordinates; in x it is ``J_phi^T M J_phi``)."""
        return self._latent.metric

    @property
    def time_law(self) -> None:
        """None: warped primitives move at their field's own speed."""
        return None

    @property
    def info(self) -> dict[str, Any]:
        """What produced the model (a copy)."""
        return dict(self._info)

    @property
    def certified(self) -> bool:
        """True: the constructor refuses a model whose check fails."""
        return True

    @property
    def certificate(self) -> WarpedCertificate:
        """What the check verified: the latent LMIs and every warp step's invertibility margin."""
        return self._certificate

    @property
    def certified_margin(self) -> float:
        """The latent LMIs' largest eigenvalue (negative: contracting)."""
        return self._certificate.margin

    @property
    def euler_dt_limit(self) -> float:
        """The largest explicit-Euler step [s] a rollout takes (in the latent coordinates)."""
        return self._latent.euler_dt_limit

    def substeps(self, dt: float) -> int:
        """Euler sub-steps per rollout step of ``dt`` [s] (:meth:`PositionPrimitive.substeps`)."""
        return self._latent.substeps(dt)

    # --- the field and its metric ----------------------------------------------------------
    def latent_coordinates(self, x: Any) -> np.ndarray:
        """``y = goal + L (phi(z) - phi(0))`` for states (d,) or (n, d)."""
        x = self._chart.check_states(x, "x")
        return self._chart.to_field(x, self.goal)

    def velocity(self, x: Any) -> np.ndarray:
        """f(x) = J_phi(z)^-1 f_latent(y) [data units / s] for states (d,) or (n, d).

        Raises:
            ParameterError: another shape, or NaN/inf.
        """
        x = self._chart.check_states(x, "x")
        out = self._velocity(np.atleast_2d(x), self.goal)
        return out[0] if x.ndim == 1 else out

    def _velocity(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        y, jac = self._chart.jacobian(x, goal)
        return np.linalg.solve(jac, self._latent.field_velocity(y, goal)[..., None])[..., 0]

    def metric_at(self, x: Any) -> np.ndarray:
        """The contraction metric in x, ``J_phi(z)^T M J_phi(z)``, shape (d, d) or (n, d, d)."""
        x = self._chart.check_states(x, "x")
        _, jac = self._chart.jacobian(np.atleast_2d(x), self.goal)
        out = np.swapaxes(jac, 1, 2) @ self.metric @ jac
        return out[0] if x.ndim == 1 else out

    def generalised_squared_distance(self, x: Any) -> np.ndarray | float:
        """``V(x) = (y - goal)^T M (y - goal)`` [data units^2]: decays like ``exp(-gamma t / T)`` along the field."""
        x = self._chart.check_states(x, "x")
        e = np.atleast_2d(self._chart.to_field(x, self.goal)) - self.goal
        out = np.einsum("ni,ij,nj->n", e, self.metric, e)
        return float(out[0]) if x.ndim == 1 else out

    def with_goal(self, goal: Any) -> WarpedPrimitive:
        """The same primitive, translated to a new goal (the certificate is kept: it lives in goal-centred coordinates)."""
        out = copy.copy(self)
        out._latent = self._latent.with_goal(goal)
        return out

    def without_time_law(self) -> WarpedPrimitive:
        """This primitive (it has no time law)."""
        return self

    # --- rollouts ------------------------------------------------------------------------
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
    ) -> Rollout:
        """Reproduce from ``x0``: explicit Euler on the latent field in ``y``, states mapped back by ``phi^-1``.

        The arguments and the result are :meth:`PositionPrimitive.rollout`'s (without a time law);
        ``tol`` [data units] defaults to 1e-6 L and ``until_converged`` stops when every state is
        within it of the goal. A push moves x; a goal change translates the field.

        Raises:
            ParameterError: bad arguments, or a ``dt`` beyond the sub-step limit.
            RolloutError: the rollout diverged (the certificate rules this out for a valid model).
        """
        schedule = check_schedule(dt, n_steps, until_converged, max_steps, None)
        chart = self._chart
        track = Track(field=self._latent, chart=chart, starts=chart.check_states(x0, "x0"), goal=self.goal,
                      goal_changes=checked_events(goal_changes, chart.check_goal, "goal_changes"),
                      pushes=checked_events(pushes, chart.check_push, "pushes"),
                      tol=1e-6 * self.length_scale if tol is None else float(tol), time_law=None, certified=True,
                      schedule=schedule)  # fmt: skip
        run([track], schedule)
        latent = np.array(track.states)  # (m, p, d), the latent coordinates
        m, p, d = latent.shape
        goals = np.array(track.goals)
        per_state = np.repeat(goals[:, None, :], p, axis=1).reshape(-1, d)
        flat = chart.from_field(latent.reshape(-1, d), per_state)
        _, jac = chart.jacobian(flat, per_state)
        velocity = np.linalg.solve(jac, np.array(track.velocities).reshape(-1, d)[..., None])[..., 0]
        x, velocity = flat.reshape(m, p, d), velocity.reshape(m, p, d)
        return Rollout(t=readonly_copy(track.dt * np.arange(m)), x=readonly_copy(x[:, 0] if track.single else x),
                       goal=readonly_copy(goals), converged=track.converged(x[-1]), tol=track.tol,
                       velocity=readonly_copy(velocity[:, 0] if track.single else velocity))  # fmt: skip

    # --- serialisation -----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able description; see :func:`cdsp.io.save` (kind ``"position-warp"``)."""
        return {"method": self.method, "latent": self._latent.to_dict(), "warp": self._warp.to_dict(),
                "info": to_jsonable(self._info, "info")}  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> WarpedPrimitive:
        """Inverse of :meth:`to_dict`; the constructors re-check the latent LMIs and every warp step."""
        if data.get("method") != "cdsp-warp":
            raise ParameterError(f"a position-warp model has method 'cdsp-warp', got {data.get('method')!r}")
        latent = PositionPrimitive.from_dict(data["latent"])
        return cls(latent=latent, warp=GaussianWarp.from_dict(data["warp"], latent.dim), info=data.get("info") or {})

    def __repr__(self) -> str:
        return (f"WarpedPrimitive(method='cdsp-warp', dim={self.dim}, K={self.n_components}, goal={self.goal.tolist()}, "
                f"warp_steps={self._warp.n_steps}, warp_margin={self._certificate.warp_margin:.3g}, "
                f"lmi_max_eig={self.certified_margin:.3g})")  # fmt: skip


register_kind(KIND, WarpedPrimitive)
