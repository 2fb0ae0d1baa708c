"""How candidates are scored: velocity error, reproduction error, and the linear baseline.

Scoring evaluates the mixture field itself (:class:`MixtureField`), which carries no
certificate: a candidate's certificate is checked separately, before it is scored.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp._arrays import map_rows_of_each
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import FitError
from cdsp.learn.options import DEFAULT_GAMMA
from cdsp.metrics import swept_error_area


@dataclasses.dataclass(frozen=True, eq=False)
class MixtureField:
    """``zdot = sum_k h_k(z) (A_k z + b_k)`` in the scaled, goal-centred frame (goal 0, L = T = 1), unchecked.

    Attributes:
        mixture: the responsibilities h_k.
        a: shape (K, d, d).
        b: shape (K, d); None for zeros (the certified methods' equilibrium at the goal).
    """

    mixture: GaussianMixture
    a: np.ndarray
    b: np.ndarray | None = None

    def velocity(self, z: np.ndarray) -> np.ndarray:
        """The field at states z, shape (n, d)."""
        b = np.zeros((self.mixture.n_components, self.mixture.dim)) if self.b is None else self.b
        h = self.mixture.responsibilities(z)
        return np.einsum("nk,kij,nj->ni", h, self.a, z) + h @ b


def baseline_velocity_mse(z: np.ndarray, v: np.ndarray) -> float:
    """Velocity error of the trivial field ``-c z`` (the best c >= 0 by least squares on the data).

    A learned field must reproduce the training velocities at least this well: a field that
    does worse (a runaway solve, a rate far too large for the data) is refused.
    """
    c = max(0.0, -float(np.sum(z * v)) / float(np.sum(z * z)))
    return float(np.mean(np.sum((v + c * z) ** 2, axis=1)))


def velocity_mse(field: MixtureField, z: np.ndarray, v: np.ndarray) -> float:
    """Mean squared velocity error of ``field`` on the samples (scaled units)."""
    return float(np.mean(np.sum((field.velocity(z) - v) ** 2, axis=1)))


def reproductions(field: MixtureField, paths, dts) -> list[np.ndarray] | None:
    """Euler reproductions (scaled units) from each path's start, as many points as it has; None if one diverges.

    All starts are integrated together, each with its own dt: the protocol the benchmarks score,
    applied to the training demonstrations as :class:`cdsp.learn.training_data.TrainingData`
    gives them (at most ``SCORING_POINTS`` steps, whatever the sample rate).
    """
    n_max = max(len(zd) for zd in paths)
    state = np.array([zd[0] for zd in paths])
    dts = np.asarray(dts)[:, None]
    path = np.empty((n_max, len(paths), state.shape[1]))
    path[0] = state
    for i in range(1, n_max):
        state = state + dts * field.velocity(state)
        if not np.all(np.isfinite(state)) or np.abs(state).max() > 1e6:
            return None
        path[i] = state
    return [path[: len(zd), j] for j, zd in enumerate(paths)]


def reproduction_sea(field: MixtureField, paths, dts) -> float:
    """Mean swept error area (scaled units) of :func:`reproductions` against the paths; inf if one diverges."""
    repros = reproductions(field, paths, dts)
    if repros is None:
        return np.inf
    return float(np.mean([swept_error_area(zd, r) for zd, r in zip(paths, repros, strict=True)]))


def data_reproduction_sea(field: MixtureField, data) -> float:
    """:func:`reproduction_sea` of a field fitted to ``data`` (a :class:`~cdsp.learn.training_data.TrainingData`),
    scored where the data say: for warped data, the reproductions mapped back and compared with the original paths."""
    frame = data.scored_in
    if frame is None:
        return reproduction_sea(field, data.paths, data.dts)
    repros = reproductions(field, data.paths, data.dts)
    if repros is None:
        return np.inf
    unmapped = map_rows_of_each(frame.unmap, repros)
    return float(np.mean([swept_error_area(path, r) for path, r in zip(frame.paths, unmapped, strict=True)]))


def worse_than_baseline(method: str, mse: float, baseline: float) -> FitError:
    """The error of a fit whose every checked candidate reproduces the velocities worse than ``-c z``."""
    return FitError(
        f"the {method} fit is refused: the learned field reproduces the training velocities worse (mean squared "
        f"error {mse:.4g}, scaled units) than the linear field -c (x - x*) fitted to the same data ({baseline:.4g}). "
        "A contraction rate far too large for the data does this: try a smaller gamma (gamma= in cdsp.fit, --gamma "
        f"on the command line; default {DEFAULT_GAMMA:g}), or check that the demonstrations move to their goal",
        velocity_error=float(mse), baseline_error=float(baseline),
    )  # fmt: skip
