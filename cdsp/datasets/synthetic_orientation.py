"""A fixed-seed synthetic set of orientation motions with noisy demonstrations (synthetic data).

Each motion turns from a random start orientation to a random goal through one via
orientation, with a minimum-jerk time law. For a share of the motions the via orientation
lies further from the goal than the start, so the angle to the goal first grows and then
shrinks (a motion a constant metric cannot follow exactly). Each demonstration of a motion
starts from a slightly different orientation, passes a slightly different via orientation,
takes a slightly different time, and carries smooth sensor-like noise that fades out at the
goal; all demonstrations of a motion end exactly at its goal.

The curves are built in the tangent space at the goal (rotation vectors ``e``,
``q = q* exp(e/2)``), where a cubic spline through start, via point and goal is smooth and
ends at rest.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicSpline

from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.spaces import quaternion as quat

N_MOTIONS = 50
N_DEMOS = 4
N_SAMPLES = 200
SEED = 2018

#: Share of motions whose angle to the goal first increases.
NON_MONOTONE_SHARE = 0.3


@dataclasses.dataclass(frozen=True, eq=False)
class OrientationMotion:
    """One synthetic motion.

    Attributes:
        name: ``"motion_00"`` ...
        goal: goal orientation, shape (4,).
        demos: the noisy demonstrations (positions are zero: orientation only).
        non_monotone: the angle to the goal first grows along the nominal motion.
    """

    name: str
    goal: np.ndarray
    demos: tuple[PoseDemonstration, ...]
    non_monotone: bool


def _random_direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _smooth_noise(rng: np.random.Generator, n: int, sigma: float, width: int = 15) -> np.ndarray:
    """Gaussian noise low-pass filtered over ``width`` samples, rescaled to std ``sigma``."""
    raw = rng.normal(size=(n + 2 * width, 3))
    kernel = np.exp(-0.5 * (np.arange(-width, width + 1) / (width / 3)) ** 2)
    smooth = np.stack([np.convolve(raw[:, i], kernel / kernel.sum(), mode="same") for i in range(3)], 1)
    smooth = smooth[width:-width]
    return sigma * smooth / max(smooth.std(), 1e-12)


def synthetic_orientation_motions(
    n_motions: int = N_MOTIONS, n_demos: int = N_DEMOS, n_samples: int = N_SAMPLES, seed: int = SEED
) -> list[OrientationMotion]:
    """The benchmark's motions; the same for the same arguments.

    Args:
        n_motions: number of motions.
        n_demos: demonstrations per motion.
        n_samples: samples per demonstration.
        seed: random seed.
    """
    rng = np.random.default_rng(seed)
    motions = []
    for m in range(n_motions):
        goal = quat.check_unit(rng.normal(size=4), normalize=True)
        goal = goal if goal[0] >= 0 else -goal
        e0 = _random_direction(rng) * rng.uniform(0.8, 2.2)
        side = np.cross(e0, _random_direction(rng))
        side = side / np.linalg.norm(side)
        non_monotone = bool(rng.uniform() < NON_MONOTONE_SHARE)
        if non_monotone:  # swing away from the goal first
            via = 1.15 * e0 + rng.uniform(0.3, 0.6) * side
            knot = 0.3
        else:
            via = rng.uniform(0.4, 0.6) * e0 + rng.uniform(0.2, 0.5) * side
            knot = 0.5
        duration = rng.uniform(2.0, 4.0)
        demos = []
        for d in range(n_demos):
            start = e0 + rng.normal(scale=0.08, size=3)
            via_d = via + rng.normal(scale=0.05, size=3)
            spline = CubicSpline([0.0, knot, 1.0], np.stack([start, via_d, np.zeros(3)]), bc_type=((1, np.zeros(3)), (1, np.zeros(3))))
            t = np.linspace(0.0, duration * (1.0 + rng.normal(scale=0.05)), n_samples)
            s = _min_jerk(t / t[-1])
            e = spline(s) + _smooth_noise(rng, n_samples, 0.01) * (1.0 - s)[:, None]
            q = quat.multiply(goal, quat.exp(0.5 * e))
            demos.append(PoseDemonstration(t, np.zeros((n_samples, 3)), q, label=f"motion_{m:02d}[{d}]"))
        motions.append(OrientationMotion(f"motion_{m:02d}", goal, tuple(demos), non_monotone))
    return motions
