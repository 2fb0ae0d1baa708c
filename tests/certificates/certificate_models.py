"""Small saved models of every kind, for the certificate tests (tests/test_certificate*.py).

Each is fitted once on the synthetic spirals of tests/conftest.py (K = 2, few samples), so a
module's fixture builds them all in a few seconds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

import cdsp
from cdsp.learn.orientation import fit_orientation
from cdsp.learn.pose import fit_pose
from cdsp.learn.time_law import fit_time_law
from tests.conftest import pose_spiral_demonstrations, spiral_demonstrations

#: The cdsp-sd settings: a small problem, the smallest check grid the certificate accepts.
SD_FAST = dict(demo_points=40, region_points=32, spare_points=16, pool_points=256, check_per_axis=24,
               convex_steps=3)  # fmt: skip
FAST = dict(n_components=2, refine_samples=100, refine_iterations=10)

#: Kinds written by :func:`save_models`.
KINDS = ("cdsp", "cdsp-timed", "cdsp-traj", "seds", "gmr", "cdsp-sd", "cdsp-warp", "orientation", "orientation-untimed",
         "pose", "pose-untimed")  # fmt: skip
#: cdsp-warp: the warped field always (on the spirals the plain field would win: no warp to tamper with).
WARP_FAST = dict(keep_plain=False, steps=20)


def save_models(directory: Path) -> dict[str, Path]:
    """Fit and save one model of each of :data:`KINDS` into ``directory``."""
    demos = spiral_demonstrations(2, n_samples=120)
    models: dict[str, Any] = {}
    models["cdsp"] = cdsp.fit(demos, **FAST)
    law = fit_time_law(models["cdsp"], [d.x - d.goal for d in demos], [d.t for d in demos])
    models["cdsp-timed"] = models["cdsp"].with_time_law(law)
    models["cdsp-traj"] = cdsp.fit(demos, method="cdsp-traj", **FAST)
    models["seds"] = cdsp.fit(demos, method="seds", **FAST)
    models["gmr"] = cdsp.fit(demos, method="gmr", n_components=2)
    models["cdsp-sd"] = cdsp.fit(demos, method="cdsp-sd", sd_options=SD_FAST, **FAST)
    models["cdsp-warp"] = cdsp.fit(demos, method="cdsp-warp", warp_options=WARP_FAST, **FAST)
    poses = pose_spiral_demonstrations(n_samples=120)
    models["orientation"] = fit_orientation(poses, n_components=2, refine_samples=100, refine_iterations=10)
    models["orientation-untimed"] = models["orientation"].without_time_law()
    models["pose"] = fit_pose(poses, n_components=2, refine_samples=100, refine_iterations=10)
    models["pose-untimed"] = cdsp.PosePrimitive(models["pose"].position.without_time_law(),
                                                models["pose"].orientation.without_time_law())  # fmt: skip
    return {name: cdsp.save(model, directory / f"{name}.json") for name, model in models.items()}


def read_model(path: Path) -> dict[str, Any]:
    """The file's document (header and model)."""
    return json.loads(path.read_text(encoding="utf-8"))


def write_model(document: dict[str, Any], path: Path) -> Path:
    path.write_text(json.dumps(document), encoding="utf-8")
    return path


def position_parts(primitive: Any) -> list[tuple[str, Any]]:
    """The position fields inside a primitive of any kind, with where they are."""
    if hasattr(primitive, "field"):
        return [("orientation field", primitive.field)]
    if hasattr(primitive, "orientation"):
        return [("position", primitive.position), ("orientation field", primitive.orientation.field)]
    return [("position", primitive)]


def start_states(field: Any, n: int, seed: int) -> np.ndarray:
    """``n`` random states of a field's certified set, goal-centred distance up to its length scale."""
    rng = np.random.default_rng(seed)
    if hasattr(field, "sample_certified_region"):
        return field.sample_certified_region(n, seed=seed)
    direction = rng.normal(size=(n, field.dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return field.goal + direction * field.length_scale * rng.uniform(0.05, 1.0, size=(n, 1))
