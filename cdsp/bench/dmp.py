"""The peer a user would pick for poses: the Cartesian (quaternion) DMP of ``movement-primitives``.

A DMP imitates one trajectory. It is fitted here on a single pose trajectory and run open
loop from a given start pose to a given goal pose, on the demonstration's own clock
(``execution_time`` = the trajectory's duration, output every ``dt``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from cdsp.spaces import quaternion as quat

#: Weights (basis functions) per dimension; movement-primitives' default is 10.
N_WEIGHTS = 30


def fit_dmp(t: np.ndarray, position: np.ndarray, quaternion: np.ndarray, n_weights: int = N_WEIGHTS) -> tuple[Any, float]:
    """Fit a Cartesian DMP on one trajectory.

    Args:
        t: shape (n,) [s], uniform.
        position: shape (n, 3).
        quaternion: shape (n, 4), (w, x, y, z) (pytransform3d's order too).
        n_weights: basis functions per dimension.

    Returns:
        ``(dmp, fit seconds)``.
    """
    from movement_primitives.dmp import CartesianDMP

    t = np.asarray(t, dtype=np.float64) - t[0]
    tic = time.perf_counter()
    dmp = CartesianDMP(execution_time=float(t[-1]), dt=float(t[1] - t[0]), n_weights_per_dim=n_weights)
    dmp.imitate(t, np.hstack([position, quat.make_continuous(quaternion)]))
    return dmp, time.perf_counter() - tic


def run_dmp(
    dmp: Any,
    start_position: np.ndarray,
    start_quaternion: np.ndarray,
    goal_position: np.ndarray,
    goal_quaternion: np.ndarray,
    n_samples: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Run a fitted DMP open loop for ``n_samples`` samples of its ``dt``.

    Returns:
        ``(position (n_samples, 3), quaternion (n_samples, 4))``; when the DMP's clock gives
        fewer samples (``n_samples`` beyond its execution time is run on), the last pose is held.
    """
    dmp.configure(
        start_y=np.concatenate([start_position, start_quaternion]),
        goal_y=np.concatenate([goal_position, goal_quaternion]),
    )
    run_t = (n_samples - 1) * dmp.dt_
    _, y = dmp.open_loop(run_t=run_t)
    if len(y) < n_samples:
        y = np.vstack([y, np.repeat(y[-1:], n_samples - len(y), axis=0)])
    return y[:n_samples, :3], y[:n_samples, 3:]
