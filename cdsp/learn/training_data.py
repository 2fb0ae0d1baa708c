"""The demonstrations as every fit learns from them: scaled, goal-centred, with bounded sample counts.

All learning happens in goal-centred coordinates scaled by L = the largest distance of a
sample to the goal and T = the mean duration (``z = (x - x*) / L``, ``tau = t / T``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from cdsp.data.demonstration import Demonstration
from cdsp.learn.scoring import baseline_velocity_mse

#: Samples of one demonstration the fit's data terms (EM, the problems' velocity error, the
#: baseline) use at most: a longer demonstration is subsampled evenly, so a fit's cost does not
#: grow with the sample rate. LASA and the recorded tasks have 1000 per demonstration.
MAX_FIT_SAMPLES = 5000
#: Points of one demonstration the reproductions that score candidates are compared with (and
#: Euler steps they take) at most: a longer demonstration is resampled to this many points
#: evenly over its duration.
SCORING_POINTS = 1000


def even_subsample(n: int, m: int) -> np.ndarray:
    """Indices of ``m`` samples spread evenly over ``n`` (all of them when ``n <= m``)."""
    if n <= m:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, m).round().astype(int))


@dataclasses.dataclass(frozen=True, eq=False)
class ScoringFrame:
    """The coordinates mapped data are scored in (see :attr:`TrainingData.scored_in`).

    Attributes:
        unmap: mapped states (n, d) -> the original scaled coordinates.
        paths: the original scaled paths.
    """

    unmap: Callable[[np.ndarray], np.ndarray]
    paths: list[np.ndarray]


@dataclasses.dataclass(frozen=True, eq=False)
class TrainingData:
    """What a fit learns from and scores against, in the scaled, goal-centred frame.

    Attributes:
        goal: shape (d,), the common goal [data units].
        length: L [data units].
        duration: T [s].
        z, v: scaled positions and velocities, shape (n, d), each demonstration evenly
            subsampled to :data:`MAX_FIT_SAMPLES`.
        paths: each demonstration as reproductions are scored against, at most
            :data:`SCORING_POINTS` points (scaled).
        dts: the Euler step of each path in scaled time.
        baseline: the velocity error of the linear field ``-c z``
            (:func:`cdsp.learn.scoring.baseline_velocity_mse`).
        scored_in: for data mapped by a warp, where reproductions are scored: a reproduction (in
            these coordinates) is mapped back by ``scored_in.unmap`` and compared with
            ``scored_in.paths``, the unmapped paths; None: here, against ``paths``.
    """

    goal: np.ndarray
    length: float
    duration: float
    z: np.ndarray
    v: np.ndarray
    paths: list[np.ndarray]
    dts: list[float]
    baseline: float
    scored_in: ScoringFrame | None = None

    @classmethod
    def from_demonstrations(cls, demos: Sequence[Demonstration]) -> TrainingData:
        """The data of demonstrations that share a goal (checked by the caller)."""
        goal = demos[0].goal
        length = max(float(np.max(np.linalg.norm(dm.x - goal, axis=1))) for dm in demos)
        duration = float(np.mean([dm.duration for dm in demos]))
        z, v = _training_samples(demos, goal, length, duration)
        paths, dts = _scoring_paths(demos, goal, length, duration)
        return cls(goal, length, duration, z, v, paths, dts, baseline_velocity_mse(z, v))

    @property
    def dim(self) -> int:
        return int(self.z.shape[1])

    @property
    def scales(self) -> dict:
        """The keyword arguments that place a scaled field in the data's frame (goal, L, T)."""
        return {"goal": self.goal, "length_scale": self.length, "time_scale": self.duration}


def _training_samples(demos: Sequence[Demonstration], goal, length: float, duration: float):
    """Scaled positions and velocities, each demonstration evenly subsampled to :data:`MAX_FIT_SAMPLES`."""
    index = [even_subsample(dm.n_samples, MAX_FIT_SAMPLES) for dm in demos]
    z = np.vstack([(dm.x[i] - goal) / length for dm, i in zip(demos, index)])
    v = np.vstack([dm.xdot[i] * (duration / length) for dm, i in zip(demos, index)])
    return z, v


def _scoring_paths(demos: Sequence[Demonstration], goal, length: float, duration: float):
    """The demonstrations as reproductions are scored against: at most :data:`SCORING_POINTS` each.

    A demonstration with more samples is resampled (linear interpolation) to that many points
    evenly over its duration, so scoring takes a fixed number of Euler steps at any sample rate.

    Returns:
        (scaled paths, Euler step of each in scaled time).
    """
    paths, dts = [], []
    for dm in demos:
        if dm.n_samples <= SCORING_POINTS:
            x, dt = dm.x, dm.mean_dt
        else:
            t = np.linspace(dm.t[0], dm.t[-1], SCORING_POINTS)
            x = np.column_stack([np.interp(t, dm.t, dm.x[:, i]) for i in range(dm.dim)])
            dt = dm.duration / (SCORING_POINTS - 1)
        paths.append((x - goal) / length)
        dts.append(dt / duration)
    return paths, dts
