"""Fixtures of the robots tests: the Baxter arm and small fields fitted in well under a second."""

from __future__ import annotations

import sys
from pathlib import Path

# The pytest entry point (unlike `python -m pytest`) does not put the repository root on
# sys.path, and the editable install finds packages through a finder that comes after it:
# `import robots` would then take this folder (tests/robots) for a namespace package `robots`
# without its __init__ (no __all__). Put the root first, before robots is imported.
_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

import numpy as np
import pytest

import cdsp
from cdsp.datasets.lasa import load_lasa
from robots.baxter import BaxterArm
from robots.demos.draw import TABLE_AXES, TABLE_CENTER, pen_quaternion
from robots.fields import HeldOrientation, PlanarField

#: Fit options that are quick and converge fast on Sshape (one K, no joint refinement).
FAST_FIT = {"n_components": (8,), "refine": False}


@pytest.fixture(scope="session")
def fast_fit() -> dict:
    """Options of cdsp.fit / fit_pose for quick fits in tests."""
    return dict(FAST_FIT)


@pytest.fixture(scope="session")
def arm() -> BaxterArm:
    return BaxterArm("right")


@pytest.fixture(scope="session")
def sshape_demos():
    return load_lasa("Sshape")


@pytest.fixture(scope="session")
def draw_field(arm, sshape_demos) -> HeldOrientation:
    """Sshape on the draw demo's table, 0.2 m wide, pen held vertical."""
    primitive = cdsp.fit(sshape_demos, **FAST_FIT)
    points = np.concatenate([d.x for d in sshape_demos])
    low, high = points.min(axis=0), points.max(axis=0)
    scale = 0.2 / float(np.max(high - low))
    axes = np.array(TABLE_AXES)
    origin = np.array(TABLE_CENTER) - scale * axes @ ((low + high) / 2.0)
    return HeldOrientation(PlanarField(primitive, origin, axes, scale=scale), pen_quaternion(arm))
