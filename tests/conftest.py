"""Shared fixtures: small synthetic demonstrations that fit in well under a second."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from cdsp import Demonstration
from cdsp.exceptions import CompilerError
from cdsp.export.compiler import find_compiler


def benchmark_script(name: str):
    """The module of ``benchmarks/<name>.py`` (the benchmark scripts are files, not a package)."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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


#: Goal pose of :func:`pose_spiral_demonstrations` (position [m], quaternion (w, x, y, z)).
POSE_GOAL_POSITION = np.array([0.4, 0.1, 0.3])
POSE_GOAL_ROTVEC = np.array([0.3, -0.5, 0.8])  # [rad]


def pose_spiral_demonstrations(
    n_demos: int = 3, n_samples: int = 200, angle: float = 1.5, goal_position=None, goal_quaternion=None, seed: int = 0
):
    """Pose demonstrations whose position and orientation error follow stable linear spirals.

    Each starts ``angle`` rad (about a random axis) and 0.3 m from the goal pose and reaches it
    at t = 2 s: ``e(t) = expm(A t) e0``, ``q = q* exp(e / 2)``, ``x(t) = x* + expm(A t) x0``.
    """
    from cdsp import PoseDemonstration
    from cdsp.spaces import quaternion as quat

    rng = np.random.default_rng(seed)
    goal_position = POSE_GOAL_POSITION if goal_position is None else np.asarray(goal_position, dtype=float)
    goal_quaternion = quat.from_rotation_vector(POSE_GOAL_ROTVEC) if goal_quaternion is None else goal_quaternion
    a = -np.eye(3) * 3.0
    a[0, 1], a[1, 0] = 2.0, -2.0
    t = np.linspace(0.0, 2.0, n_samples)
    flows = np.array([expm(a * ti) for ti in t])
    demos = []
    for i in range(n_demos):
        e0, x0 = rng.normal(size=(2, 3))
        e = flows @ (angle * e0 / np.linalg.norm(e0))
        x = flows @ (0.3 * x0 / np.linalg.norm(x0))
        e[-1], x[-1] = 0.0, 0.0  # end exactly at the goal pose
        q = quat.multiply(goal_quaternion, quat.from_rotation_vector(e))
        demos.append(PoseDemonstration(t, x + goal_position, q, label=f"pose spiral[{i}]"))
    return demos


@pytest.fixture(scope="session")
def pose_demos():
    return pose_spiral_demonstrations()


@pytest.fixture(scope="session")
def c_compiler() -> list[str]:
    """The system C compiler, or a skip saying that there is none."""
    try:
        return find_compiler()
    except CompilerError as error:
        pytest.skip(f"no C compiler: {error}")
