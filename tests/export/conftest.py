"""Fixtures of the export tests: small fitted models of every kind, saved, and their exports built once.

The builds need the system C compiler; without one, every test that needs a build is skipped
with the reason (``no C compiler found ...``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import cdsp
from cdsp.data.warp import SLOPE, GaussianWarp
from cdsp.export import CompiledLibrary, export_c
from cdsp.primitives.warped import WarpedPrimitive

#: cdsp-sd on a small problem: a few convex solves, a 40 x 40 check grid (tests/learn/state_dependent).
SD_FAST = dict(demo_points=40, region_points=32, spare_points=16, pool_points=1024, check_per_axis=40, max_solves=6)


def warped(latent: cdsp.PositionPrimitive, steps: int = 25, seed: int = 0) -> WarpedPrimitive:
    """A cdsp-warp model on ``latent``: random Gaussian translations in the scaled coordinates (margins 0.2-0.6).

    Built here rather than fitted: the field and its certificate are what the export writes, whatever
    the fit chose. Its last step has a margin of 0.002 (the certificate accepts 0.001): there its
    inverse needs up to 10 safeguarded Newton iterations (10^4 states 1.5 L around the goal meet a
    few), more than the 8 of the warp's own CasADi inverse.
    """
    rng = np.random.default_rng(seed)
    radii, margins = rng.uniform(0.3, 0.8, steps), rng.uniform(0.2, 0.6, steps)
    radii[-1], margins[-1] = 0.5, 0.002
    directions = rng.normal(size=(steps, latent.dim))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    vectors = directions * ((1.0 - margins) * radii / SLOPE)[:, None]
    warp = GaussianWarp(rng.uniform(-1.0, 1.0, (steps, latent.dim)), vectors, radii)
    return WarpedPrimitive(latent=latent, warp=warp, info={"method": "cdsp-warp", "built": "tests/export/conftest.py"})


@pytest.fixture(scope="session")
def models(spiral2d, pose_demos, tmp_path_factory) -> dict[str, Path]:
    """Model files: position (cdsp, seds), cdsp-sd, cdsp-warp, gmr (uncertified), pose, and the pose's orientation part."""
    folder = tmp_path_factory.mktemp("models")
    pose = cdsp.fit_pose(pose_demos, n_components=3, refine=False)
    position = cdsp.fit(spiral2d, n_components=3, refine=False)
    primitives = {
        "position": position,
        "warp": warped(position),
        "seds": cdsp.fit(spiral2d, method="seds", n_components=3, refine=False),
        "sd": cdsp.fit(spiral2d, method="cdsp-sd", n_components=3, refine_samples=100, refine_iterations=10,
                       sd_options=SD_FAST),
        "gmr": cdsp.fit(spiral2d, method="gmr", n_components=3),
        "pose": pose,
        "orientation": pose.orientation,
    }  # fmt: skip
    return {key: cdsp.save(primitive, folder / f"{key}.json") for key, primitive in primitives.items()}


@pytest.fixture(scope="session")
def exports(models, c_compiler, tmp_path_factory) -> dict[str, Path]:
    """Each certified model exported and built (the C prefix is the file's stem)."""
    folder = tmp_path_factory.mktemp("exports")
    return {key: export_c(path, folder / key) for key, path in models.items() if key != "gmr"}


@pytest.fixture(scope="session")
def libraries(exports) -> dict[str, CompiledLibrary]:
    return {key: CompiledLibrary(path) for key, path in exports.items()}
