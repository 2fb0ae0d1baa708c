"""Workspace regions: the box a state-dependent contraction metric is enforced and verified on.

A state-dependent metric's contraction condition is checked pointwise
(docs/design.md#the-state-dependent-metric), so its certificate only holds on the region where
it was checked. :class:`Box` is that region
(axis-aligned, in data units); :class:`CertifiedRegion` is what a verified model records: the
box, the sublevel ``{x in box : V(x - goal) <= level}`` of the generalised squared distance
``V(e) = e^T M(x) e`` that lies inside it, and the worst margin found by the dense check.

The default box is the demonstrations' bounding box (goal included) enlarged by a multiple of
its size per side (:data:`DEFAULT_REGION_MARGIN`): the goal of a demonstration lies on the
edge of the demonstrations' own box, and the certified sublevel is capped by the box's
faces, so a small enlargement certifies little more than a neighbourhood of the goal.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.exceptions import ParameterError

#: Default enlargement of the demonstrations' bounding box, as a multiple of its size per side
#: (2: the box is 5 times the demonstrations' extent; with 0.25 the certified sublevel held
#: 23 of the 210 LASA demonstration starts).
DEFAULT_REGION_MARGIN = 2.0

#: Where a certified region's certificate holds: the sublevel in its box, or all of R^d.
SCOPES = ("box", "global")


@dataclasses.dataclass(frozen=True, eq=False)
class Box:
    """An axis-aligned box ``lower <= x <= upper`` [data units].

    Attributes:
        lower: shape (d,).
        upper: shape (d,), strictly above ``lower`` on every axis.

    Raises:
        ParameterError: non-finite bounds, mismatched shapes, or an empty box
            (``upper <= lower`` on some axis).
    """

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=np.float64)
        upper = np.asarray(self.upper, dtype=np.float64)
        if lower.ndim != 1 or lower.shape != upper.shape or lower.size == 0:
            raise ParameterError(
                f"a region box needs lower and upper corners of the same shape (d,), got {lower.shape} and {upper.shape}"
            )
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ParameterError(f"region box corners must be finite, got lower {lower.tolist()} upper {upper.tolist()}")
        empty = np.flatnonzero(upper <= lower)
        if empty.size:
            axis = int(empty[0])
            raise ParameterError(
                f"empty region box: upper[{axis}] = {upper[axis]:g} is not above lower[{axis}] = {lower[axis]:g}"
            )
        object.__setattr__(self, "lower", readonly_copy(lower))
        object.__setattr__(self, "upper", readonly_copy(upper))

    @classmethod
    def from_value(cls, value: Any) -> Box:
        """A box from a :class:`Box`, a ``(d, 2)`` array of ``[low, high]`` rows, or a ``(lower, upper)`` pair."""
        if isinstance(value, Box):
            return value
        if isinstance(value, Mapping):
            if set(value) != {"lower", "upper"}:
                raise ParameterError(f"expected a region box mapping with keys 'lower' and 'upper', got keys {sorted(map(str, value))}")
            return cls(value["lower"], value["upper"])
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ParameterError(f"expected a region box as a (d, 2) array of [low, high] rows, got {value!r}") from None
        if array.ndim != 2 or array.shape[1] != 2:
            raise ParameterError(f"expected a region box as a (d, 2) array of [low, high] rows, got shape {array.shape}")
        return cls(array[:, 0], array[:, 1])

    @classmethod
    def around(cls, points: np.ndarray, margin: float = DEFAULT_REGION_MARGIN) -> Box:
        """The bounding box of ``points`` (n, d), enlarged by ``margin`` of its size per side."""
        if not (np.isfinite(margin) and margin >= 0):
            raise ParameterError(f"region margin must be a non-negative fraction, got {margin!r}")
        points = np.asarray(points, dtype=np.float64)
        low, high = points.min(axis=0), points.max(axis=0)
        size = np.maximum(high - low, 1e-9 * max(1.0, float(np.abs(points).max())))
        return cls(low - margin * size, high + margin * size)

    @property
    def dim(self) -> int:
        return int(self.lower.shape[0])

    @property
    def size(self) -> np.ndarray:
        """Edge lengths, shape (d,)."""
        return self.upper - self.lower

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    def contains(self, x: Any) -> np.ndarray | bool:
        """Whether states (d,) or (n, d) lie in the closed box."""
        x = np.asarray(x, dtype=np.float64)
        inside = np.all((x >= self.lower) & (x <= self.upper), axis=-1)
        return bool(inside) if inside.ndim == 0 else inside

    def strictly_contains(self, x: Any) -> bool:
        """Whether one state (d,) lies in the open box (the goal must: the certificate needs room around it)."""
        x = np.asarray(x, dtype=np.float64)
        return bool(np.all((x > self.lower) & (x < self.upper)))

    def translated(self, offset: np.ndarray) -> Box:
        return Box(self.lower + offset, self.upper + offset)

    def scaled(self, origin: np.ndarray, length: float) -> Box:
        """The box in coordinates ``(x - origin) / length``."""
        return Box((self.lower - origin) / length, (self.upper - origin) / length)

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` scrambled Sobol points in the box (scipy.stats.qmc), shape (n, d); deterministic for a seed."""
        from scipy.stats import qmc

        with warnings.catch_warnings():  # a Sobol size that is not a power of 2 only loses balance
            warnings.simplefilter("ignore", UserWarning)
            unit = qmc.Sobol(self.dim, scramble=True, seed=seed).random(int(n))
        return self.lower + unit * self.size

    def grid(self, per_axis: int) -> np.ndarray:
        """Cell centres of a regular grid of ``per_axis``^d cells, shape (per_axis^d, d)."""
        axes = [self.lower[i] + (np.arange(per_axis) + 0.5) * self.size[i] / per_axis for i in range(self.dim)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.dim)

    def boundary(self, per_axis: int) -> np.ndarray:
        """Points on the box's faces: a regular ``per_axis``^(d-1) grid on each of the 2d faces."""
        faces = []
        for axis in range(self.dim):
            others = [i for i in range(self.dim) if i != axis]
            axes = [np.linspace(self.lower[i], self.upper[i], per_axis) for i in others]
            mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(others))
            for value in (self.lower[axis], self.upper[axis]):
                face = np.empty((len(mesh), self.dim))
                face[:, others] = mesh
                face[:, axis] = value
                faces.append(face)
        return np.vstack(faces)

    def to_dict(self) -> dict[str, list[float]]:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist()}

    def __repr__(self) -> str:
        return f"Box(lower={self.lower.tolist()}, upper={self.upper.tolist()})"


def resolve_region(region: Any, points: np.ndarray, goal: np.ndarray, margin: float = DEFAULT_REGION_MARGIN) -> Box:
    """The box a state-dependent fit works on.

    Args:
        region: None for the default (bounding box of ``points`` and ``goal`` enlarged by
            ``margin``), or a user box (see :meth:`Box.from_value`).
        points: shape (n, d), the demonstrations' samples [data units].
        goal: shape (d,).
        margin: enlargement of the default box, a fraction of its size per side.

    Raises:
        ParameterError: an empty box, a box of the wrong dimension, or one whose interior
            does not contain the goal.
    """
    goal = np.asarray(goal, dtype=np.float64)
    if region is None:
        box = Box.around(np.vstack([points, goal[None, :]]), margin)
    else:
        box = Box.from_value(region)
    if box.dim != goal.shape[0]:
        raise ParameterError(f"the region box has dimension {box.dim}, the demonstrations {goal.shape[0]}")
    if not box.strictly_contains(goal):
        raise ParameterError(
            f"the region box {box.to_dict()} does not contain the goal {goal.tolist()} in its interior: "
            "a contraction certificate needs the goal inside the region"
        )
    return box


@dataclasses.dataclass(frozen=True, eq=False)
class CertifiedRegion:
    """Where a state-dependent model's certificate holds, relative to its goal.

    The condition ``J^T M + M J + Mdot <= -gamma M`` was verified on a dense grid over
    ``box``; ``V(e) = e^T M(x) e`` decays like ``exp(-gamma t / T)`` while the state is in the
    box, so ``{x in box : V(x - goal) <= level}`` (level = minimum of V on the box's faces,
    shrunk by a safety factor) is forward invariant and every start in it converges.

    A *global* region (``scope="global"``) is what a model whose M_j are all one constant
    metric M records when ``A_k^T M + M A_k + gamma M < 0`` for every k: the condition's matrix
    is then a convex combination of those LMI matrices at every state (Mdot = 0), so it holds
    on all of R^d and every start converges. ``level`` is then inf, ``margin`` and
    ``lipschitz_margin`` are the LMIs' largest eigenvalue (a bound, not an estimate), and
    ``box`` is only the box the fit worked on (reported, not a limit). The check on load
    (:func:`cdsp.certificates.pointwise.check_pointwise`) re-verifies the LMIs instead of the grid.

    Attributes:
        box: the verified box for ``goal`` [data units].
        goal: shape (d,); the region moves with the goal (:meth:`with_goal`).
        level: the sublevel c of V [data units^2] (inf for a global region).
        margin: largest eigenvalue of ``J^T M + M J + Mdot + gamma M`` over the check grid
            (scaled units; negative means verified); for a global region, of the LMIs.
        per_axis: the check grid has ``per_axis``^d cell centres.
        lipschitz_margin: ``margin`` plus an estimated Lipschitz constant times half a grid
            cell per axis: an estimate (not a bound) of the worst value between check points.
        scope: ``"box"`` (the sublevel inside ``box``) or ``"global"`` (all of R^d).
    """

    box: Box
    goal: np.ndarray
    level: float
    margin: float
    per_axis: int
    lipschitz_margin: float
    scope: str = "box"

    def __post_init__(self) -> None:
        object.__setattr__(self, "goal", readonly_copy(self.goal))
        if self.goal.shape != (self.box.dim,):
            raise ParameterError(f"certified region: goal of shape {self.goal.shape} for a box of dimension {self.box.dim}")
        if self.scope not in SCOPES:
            raise ParameterError(f"certified region: scope {self.scope!r} is not one of {list(SCOPES)}")
        if self.scope == "global":
            object.__setattr__(self, "level", float("inf"))

    @property
    def is_global(self) -> bool:
        """Whether the certificate holds on all of R^d (one constant metric, its LMIs)."""
        return self.scope == "global"

    def describe(self) -> str:
        """One line: where the certificate holds."""
        if self.is_global:
            return (f"global: all of R^{self.box.dim} (one constant metric, A_k^T M + M A_k + gamma M < 0 for every k; "
                    f"largest eigenvalue {self.margin:.3g})")
        return (f"box {np.round(self.box.lower, 6).tolist()} .. {np.round(self.box.upper, 6).tolist()}, "
                f"V(x) <= {self.level:.4g} (dense check on {self.n_checked} states, margin {self.margin:.3g})")

    @property
    def n_checked(self) -> int:
        return int(self.per_axis**self.box.dim)

    def with_goal(self, goal: np.ndarray) -> CertifiedRegion:
        goal = np.asarray(goal, dtype=np.float64)
        return dataclasses.replace(self, box=self.box.translated(goal - self.goal), goal=goal)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able; a global region stores ``"scope": "global"`` and ``"level": null``."""
        return {
            "box": self.box.to_dict(), "goal": self.goal.tolist(), "level": None if self.is_global else self.level,
            "margin": self.margin, "per_axis": self.per_axis, "lipschitz_margin": self.lipschitz_margin,
            "scope": self.scope,
        }  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CertifiedRegion:
        """Inverse of :meth:`to_dict` (a file without ``"scope"`` holds a box region).

        Raises:
            ParameterError: an unknown scope, or a box region without a numeric level.
        """
        scope = data.get("scope", "box")
        if scope not in SCOPES:
            raise ParameterError(f"certified region: scope {scope!r} is not one of {list(SCOPES)}")
        level = data["level"]
        if scope == "box" and (level is None or isinstance(level, bool)):
            raise ParameterError(f"certified region: a box region needs a numeric level, got {level!r}")
        return cls(
            box=Box.from_value(data["box"]), goal=np.asarray(data["goal"], dtype=np.float64),
            level=float("inf") if scope == "global" else float(level), margin=float(data["margin"]),
            per_axis=int(data["per_axis"]), lipschitz_margin=float(data["lipschitz_margin"]), scope=scope,
        )  # fmt: skip
