"""Position primitives certified by a state-dependent contraction metric (method ``cdsp-sd``).

The field is a :class:`~cdsp.primitives.position.PositionPrimitive`'s, ``xdot = sum_k h_k(z) A_k z L / T``;
the certificate is different (docs/design.md#the-state-dependent-metric): with ``M(z) = sum_j w_j(z) M_j`` the
pointwise condition ``J^T M + M J + Mdot <= -gamma M`` was verified on a dense grid over a box,
and ``V(x) = (x - x*)^T M(z) (x - x*)`` decays like ``exp(-gamma t / T)`` while the state stays
in the box. The certified region is the sublevel ``{x in box : V(x) <= level}`` inside it
(:class:`cdsp.certificates.region.CertifiedRegion`), or all of R^d when every M_j is one
constant metric whose LMIs hold (a *global* region). Outside it the model has no guarantee, and
:meth:`StateDependentPrimitive.rollout` warns (:class:`~cdsp.exceptions.RegionWarning`) when a
state leaves it.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.certificates.contraction import (
    generalised_squared_distance,
    state_dependent_metric,
    verify_pointwise_condition,
)
from cdsp.certificates.region import CertifiedRegion
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import ParameterError, RegionWarning
from cdsp.io import register_kind, to_jsonable
from cdsp.primitives.position import PositionPrimitive, Rollout
from cdsp.primitives.rollout import Track

#: Model-file kind of :class:`StateDependentPrimitive` (see :func:`cdsp.io.register_kind`).
KIND = "position-sd"


class StateDependentPrimitive(PositionPrimitive):
    """A position primitive certified by ``M(z) = sum_j w_j(z) M_j`` on a region.

    It has :class:`~cdsp.primitives.position.PositionPrimitive`'s interface (``goal``, ``dim``,
    ``velocity``, ``rollout``, ``with_goal``, ``method``, ``info``, ``certified``,
    ``to_dict``/``from_dict``), plus the certificate: ``metrics``, ``certified_region``,
    ``generalised_squared_distance`` and ``in_certified_region``. ``metric`` is None (there is
    no constant metric); :attr:`certified_margin` is the largest eigenvalue of
    ``J^T M + M J + Mdot + gamma M`` over the check grid, and :attr:`certificate` a
    :class:`~cdsp.certificates.pointwise.PointwiseCertificate`.

    Args:
        goal: shape (d,) [data units].
        length_scale: L [data units].
        time_scale: T [s].
        mixture: responsibilities h_k over z = (x - goal) / L of the field.
        metric_mixture: responsibilities w_j of the metric.
        a: shape (K, d, d), scaled units.
        metrics: shape (K, d, d), the symmetric positive definite M_j (dimensionless).
        gamma: contraction rate in scaled time.
        region: where the condition was verified, for ``goal`` (data units).
        method: ``"cdsp-sd"``.
        info: what produced the model.
    """

    kind = KIND
    _methods = ("cdsp-sd",)
    _metric_methods = ()

    def __init__(
        self,
        *,
        goal: np.ndarray,
        length_scale: float,
        time_scale: float,
        mixture: GaussianMixture,
        a: np.ndarray,
        metric_mixture: GaussianMixture,
        metrics: np.ndarray,
        gamma: float,
        region: CertifiedRegion,
        method: str = "cdsp-sd",
        info: Mapping[str, Any] | None = None,
    ) -> None:
        self._set_field(goal=goal, length_scale=length_scale, time_scale=time_scale, mixture=mixture, a=a, b=None,
                        metric=None, gamma=gamma, method=method, info=info)  # fmt: skip
        metrics = readonly_copy(metrics)
        k, d = metric_mixture.n_components, self.dim
        if metric_mixture.dim != d or metrics.shape != (k, d, d):
            raise ParameterError(
                f"expected a metric mixture of dimension {d} and metrics of shape ({k}, {d}, {d}), "
                f"got dimension {metric_mixture.dim} and {metrics.shape}"
            )
        if not isinstance(region, CertifiedRegion) or region.box.dim != d:
            raise ParameterError(f"expected a CertifiedRegion of dimension {d}, got {region!r}")
        self._metrics = metrics
        self._metric_mixture = metric_mixture
        self._region = region.with_goal(self.goal)
        # The whole certificate (M_j, gamma, the dense re-verification on the stored region).
        self._certify(None)

    # --- the certificate ---------------------------------------------------------------
    @property
    def metrics(self) -> np.ndarray:
        """The M_j, shape (K, d, d) (dimensionless: M(z) is a metric on z = (x - goal) / L)."""
        return self._metrics

    @property
    def metric_mixture(self) -> GaussianMixture:
        """The weights w_j(z) of ``M(z) = sum_j w_j(z) M_j`` (the field's mixture, widened)."""
        return self._metric_mixture

    @property
    def metric(self) -> None:
        """None: the metric depends on the state (see :meth:`metric_at`)."""
        return None

    @property
    def certified_region(self) -> CertifiedRegion:
        """Box and sublevel where the certificate holds (moves with :meth:`with_goal`)."""
        return self._region

    def metric_at(self, x: Any) -> np.ndarray:
        """M(z) at states (d,) or (n, d) [dimensionless], shape (d, d) or (n, d, d)."""
        x = self._chart.check_states(x, "x")
        out = state_dependent_metric((np.atleast_2d(x) - self.goal) / self.length_scale, self._metric_mixture,
                                     self._metrics)  # fmt: skip
        return out[0] if x.ndim == 1 else out

    def generalised_squared_distance(self, x: Any) -> np.ndarray | float:
        """``V(x) = (x - goal)^T M(z) (x - goal)`` [data units^2] for states (d,) or (n, d)."""
        x = self._chart.check_states(x, "x")
        out = self._distance(np.atleast_2d(x), self.goal)
        return float(out[0]) if x.ndim == 1 else out

    def _distance(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        z = (x - goal) / self.length_scale
        return self.length_scale**2 * generalised_squared_distance(z, self._metric_mixture, self._metrics)

    def in_certified_region(self, x: Any) -> np.ndarray | bool:
        """Whether states (d,) or (n, d) lie in the certified region (box and sublevel)."""
        x = self._chart.check_states(x, "x")
        inside = self._inside(np.atleast_2d(x), self.goal)
        return bool(inside[0]) if x.ndim == 1 else inside

    def _inside(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return self._inside_many(x, np.broadcast_to(goal, x.shape))

    def sample_certified_region(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` uniform random states of the certified region (rejection from its box), shape (n, d).

        A global region is sampled in the box the fit worked on.

        Raises:
            ParameterError: the region holds (almost) none of the box (fewer than 1 in 10^5 draws).
        """
        rng = np.random.default_rng(seed)
        box, found, drawn = self._region.box, [], 0
        while sum(len(f) for f in found) < n:
            draws = box.lower + rng.random((max(4 * n, 1000), self.dim)) * box.size
            drawn += len(draws)
            found.append(draws[self._inside(draws, self.goal)])
            if drawn >= 100_000 and sum(len(f) for f in found) < n * drawn / 1e7:
                raise ParameterError(f"the certified region holds almost none of its box {box}")
        return np.vstack(found)[:n]

    def verify(self) -> dict[str, Any]:
        """Repeat the dense check on the certified box's grid (as :func:`cdsp.fit` ran it)."""
        box = self._region.box.scaled(self._region.goal, self.length_scale)
        return verify_pointwise_condition(self.mixture, self.a, self._metric_mixture, self._metrics, self.gamma, box,
                                          self._region.per_axis)  # fmt: skip

    # --- evaluation --------------------------------------------------------------------
    def _result(self, track: Track) -> Rollout:
        """The rollout (:meth:`PositionPrimitive.rollout`), warning once if a state is outside the certified region.

        The region moves with the goal in force (``goal_changes``).

        Warns:
            RegionWarning: some state of the rollout (the start included) is outside the
                certified region: the certificate does not cover that part of the motion.
        """
        run = super()._result(track)
        states = run.x if run.x.ndim == 3 else run.x[:, None, :]
        _, starts, d = states.shape
        goals = np.repeat(run.goal[:, None, :], starts, axis=1).reshape(-1, d)
        flat = states.reshape(-1, d)
        outside = np.ones(len(flat), dtype=bool)
        for chunk in range(0, len(flat), 100_000):
            part = slice(chunk, chunk + 100_000)
            outside[part] = ~self._inside_many(flat[part], goals[part])
        if np.any(outside):
            first = int(np.flatnonzero(outside)[0])
            step, start = divmod(first, starts)
            where = f"start {start} " if starts > 1 else ""
            warnings.warn(
                f"cdsp-sd rollout: {where}left the certified region at step {step} "
                f"(x = {np.round(flat[first], 6).tolist()}; region: box {self._region.box.to_dict()} around goal "
                f"{self._region.goal.tolist()}, V <= {self._region.level:.6g}); the contraction certificate "
                f"does not hold there ({int(outside.sum())} of {len(flat)} states outside)",
                RegionWarning,
                stacklevel=3,  # the caller of rollout
            )
        return run

    def _inside_many(self, x: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """:meth:`_inside` with one goal per state (every state, for a global region)."""
        region = self._region
        if region.is_global:
            return np.ones(len(x), dtype=bool)
        in_box = region.box.contains(x - goals + region.goal)
        inside = np.zeros(len(x), dtype=bool)
        if np.any(in_box):
            z = (x[in_box] - goals[in_box]) / self.length_scale
            v = self.length_scale**2 * generalised_squared_distance(z, self._metric_mixture, self._metrics)
            inside[in_box] = v <= region.level
        return inside

    def with_goal(self, goal: np.ndarray) -> StateDependentPrimitive:
        """The same primitive, translated to a new goal (the certified region moves with it).

        The certificate is kept: it lives in goal-centred scaled coordinates, where a translation
        changes nothing.
        """
        moved = super().with_goal(goal)
        moved._region = self._region.with_goal(moved.goal)
        return moved

    # --- serialisation -----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able description; see :func:`cdsp.io.save` (kind ``"position-sd"``)."""
        return {
            **self._field_dict(),
            "metric_mixture": self._metric_mixture.to_dict(),
            "metrics": self._metrics.tolist(),
            "gamma": self.gamma,
            "region": self._region.to_dict(),
            "info": to_jsonable(self._info, "info"),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StateDependentPrimitive:
        """Inverse of :meth:`to_dict`; the constructor repeats the dense check and refuses a model that fails it."""
        return cls(
            **cls._field_arguments(data),
            metric_mixture=GaussianMixture.from_dict(data["metric_mixture"]),
            metrics=np.asarray(data["metrics"], dtype=np.float64),
            gamma=data["gamma"],
            region=CertifiedRegion.from_dict(data["region"]),
        )

    def __repr__(self) -> str:
        return (
            f"StateDependentPrimitive(method={self.method!r}, dim={self.dim}, K={self.n_components}, "
            f"goal={self.goal.tolist()}, certified_margin={self.certified_margin:.3g})"
        )


register_kind(KIND, StateDependentPrimitive)
