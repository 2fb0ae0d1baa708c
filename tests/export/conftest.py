"""Fixtures of the export tests: small fitted models of every kind, saved, and their exports built once.

The builds need the system C compiler; without one, every test that needs a build is skipped
with the reason (``no C compiler found ...``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

import cdsp
from cdsp.export import CompiledLibrary, export_c

#: cdsp-sd on a small problem: a few convex solves, a 40 x 40 check grid (tests/learn/state_dependent).
SD_FAST = dict(demo_points=40, region_points=32, spare_points=16, pool_points=1024, check_per_axis=40, max_solves=6)


@pytest.fixture(scope="session")
def models(spiral2d, pose_demos, tmp_path_factory) -> dict[str, Path]:
    """Model files: position (cdsp, seds), cdsp-sd, gmr (uncertified), pose, and the pose's orientation part."""
    folder = tmp_path_factory.mktemp("models")
    pose = cdsp.fit_pose(pose_demos, n_components=3, refine=False)
    primitives = {
        "position": cdsp.fit(spiral2d, n_components=3, refine=False),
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
