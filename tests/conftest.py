"""Shared fixtures: small synthetic demonstrations that fit in well under a second."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from cdsp import Demonstration


def spiral_demonstrations(dim: int = 2, n_demos: int = 3, n_samples: int = 200, goal=None, seed: int = 0):
    """Demonstrations of a stable linear spiral xdot = A (x - goal), from a few starts."""
    rng = np.random.default_rng(seed)
    goal = np.zeros(dim) if goal is None else np.asarray(goal, dtype=float)
    a = -np.eye(dim) * 3.0
    a[0, 1], a[1, 0] = 4.0, -4.0
    t = np.linspace(0.0, 2.0, n_samples)
    demos = []
    for i in range(n_demos):
        start = rng.normal(size=dim)
        start = 100.0 * start / np.linalg.norm(start)
        x = np.array([expm(a * ti) @ start for ti in t]) + goal
        x[-1] = goal  # demonstrations end exactly at the goal, as recorded ones are aligned
        demos.append(Demonstration.from_positions(t, x, goal=goal, label=f"spiral[{i}]"))
    return demos


@pytest.fixture(scope="session")
def spiral2d():
    return spiral_demonstrations(2)


@pytest.fixture(scope="session")
def spiral3d():
    return spiral_demonstrations(3, goal=[10.0, -5.0, 3.0])
