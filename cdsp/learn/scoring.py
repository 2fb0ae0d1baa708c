"""How candidates are scored: velocity error, reproduction error, and the linear baseline.

Scoring evaluates the mixture field itself (:class:`MixtureField`), which carries no
certificate: a candidate's certificate is checked separately, before it is scored.
"""

from __future__ import annotations

import dataclasses
import functools

import casadi as ca
import numpy as np

from cdsp._arrays import map_rows_of_each
from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import FitError
from cdsp.learn.constant_metric.problem import mixture_velocity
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


#: A run whose state leaves this box (scaled units: a million times the motion's size) has diverged.
DIVERGED = 1e6

#: Euler steps per call of the CasADi loop: building a loop of N steps takes longer the larger N
#: (7 ms for 64, 55 ms for 1000), so runs are chunked.
EULER_CHUNK = 64


def euler_run(field: MixtureField, starts: np.ndarray, dts, n_steps: int) -> np.ndarray:
    """The states after each of ``n_steps`` Euler steps of ``field`` from ``starts`` (n, d), each with its dt.

    Run in CasADi (:func:`_euler_steps`): the NumPy loop cost about 40 us a step, and the fits run
    hundreds of thousands of steps to score their candidates; CasADi's loop also leaves Python's
    lock to the other thread of a two-thread fit.

    Args:
        dts: one step length for all starts, or one per start.

    Returns:
        shape (n_steps, n, d); non-finite where a run overflowed.
    """
    starts = np.asarray(starts, dtype=np.float64)
    n, d = starts.shape
    if n_steps == 0:
        return np.empty((0, n, d))
    mixture = field.mixture
    inv_chol, log_norm = mixture.whitening
    b = np.zeros((mixture.n_components, d)) if field.b is None else field.b
    steps = np.broadcast_to(np.asarray(dts, dtype=np.float64).reshape(-1), (n,))[None, :]
    run = _euler_steps(mixture.n_components, d, n)
    constants = (mixture.means.ravel(), inv_chol.ravel(), log_norm, field.a.ravel(), b.ravel())
    chunks, state = [], starts.T
    for _ in range(-(-n_steps // EULER_CHUNK)):  # whole chunks; the last one's extra steps are dropped
        states = np.asarray(run(state, steps, *constants))
        chunks.append(states)
        state = states[:, -n:]
    return np.concatenate(chunks, axis=1).reshape(d, -1, n)[:, :n_steps].transpose(1, 2, 0)


@functools.lru_cache(maxsize=64)
def _euler_steps(k: int, d: int, n: int) -> ca.Function:
    """EULER_CHUNK Euler steps of a mixture field from n states: every state after every step, (d, EULER_CHUNK * n)."""
    z, dt = ca.SX.sym("z", d, n), ca.SX.sym("dt", 1, n)
    means, inv_chol, log_norm = ca.SX.sym("means", k * d), ca.SX.sym("inv_chol", k * d * d), ca.SX.sym("log_norm", k)
    a, b = ca.SX.sym("a", k * d * d), ca.SX.sym("b", k * d)
    logs = []
    for c in range(k):
        whitened = ca.reshape(inv_chol[c * d * d : (c + 1) * d * d], d, d).T @ (z - ca.repmat(means[c * d : (c + 1) * d], 1, n))
        logs.append(log_norm[c] - 0.5 * ca.sum1(whitened * whitened))
    a_list = [ca.reshape(a[c * d * d : (c + 1) * d * d], d, d).T for c in range(k)]
    offsets = [ca.repmat(b[c * d : (c + 1) * d], 1, n) for c in range(k)]
    velocity = mixture_velocity(logs, a_list, z, offsets)
    step = ca.Function("euler_step", [z, dt, means, inv_chol, log_norm, a, b], [z + ca.repmat(dt, d, 1) * velocity])
    return step.mapaccum("euler_run", EULER_CHUNK)


def reproductions(field: MixtureField, paths, dts) -> list[np.ndarray] | None:
    """Euler reproductions (scaled units) from each path's start, as many points as it has; None if one diverges.

    All starts are integrated together, each with its own dt: the protocol the benchmarks score,
    applied to the training demonstrations as :class:`cdsp.learn.training_data.TrainingData`
    gives them (at most ``SCORING_POINTS`` steps, whatever the sample rate).
    """
    n_max = max(len(zd) for zd in paths)
    starts = np.array([zd[0] for zd in paths])
    path = np.concatenate([starts[None], euler_run(field, starts, dts, n_max - 1)])
    if not np.all(np.isfinite(path)) or np.abs(path).max() > DIVERGED:
        return None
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
