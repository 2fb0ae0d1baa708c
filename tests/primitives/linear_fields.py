"""Linear fields ``f(x) = -r (x - goal)`` built by hand (no fit), for tests that write each step out."""

import numpy as np

from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.primitives.position import PositionPrimitive

RATE = 2.0


def linear(dim=2, rate=RATE, goal=None, method="cdsp"):
    """``xdot = -rate (x - goal)``: certified with M = I, gamma = rate (or the same numbers as gmr)."""
    mixture = GaussianMixture(priors=np.ones(1), means=np.zeros((1, dim)), covariances=np.eye(dim)[None])
    certified = method == "cdsp"
    return PositionPrimitive(goal=np.zeros(dim) if goal is None else np.asarray(goal, dtype=float), length_scale=1.0,
                             time_scale=1.0, mixture=mixture, a=-rate * np.eye(dim)[None],
                             metric=np.eye(dim) if certified else None, gamma=rate if certified else None,
                             method=method)  # fmt: skip


def euler(x, goal, dt, n_sub=1, rate=RATE):
    for _ in range(n_sub):
        x = x + (dt / n_sub) * (-rate * (x - goal))
    return x
