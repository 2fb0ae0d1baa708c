"""The export of a cdsp-sd model whose region is global (a constant-metric candidate): entry points and header text."""

from __future__ import annotations

import numpy as np

import cdsp
from cdsp.export import description, entry_points
from tests.conftest import spiral_demonstrations


def test_a_global_region_exports_as_every_state_inside():
    model = cdsp.fit(spiral_demonstrations(2, n_samples=120), method="cdsp-sd", n_components=2, refine_samples=100,
                     refine_iterations=10, sd_options={"convex_steps": 0, "check_per_axis": 24})  # fmt: skip
    assert model.certified_region.is_global
    (region,) = [e for e in entry_points.entry_points(model) if e.name == "region"]
    far = model.certified_region.box.upper * 1e3
    v_inside = np.asarray(region.function(far, model.goal)).ravel()
    assert v_inside[1] == 1.0 and v_inside[0] > 0
    text = "\n".join(description.describe(model, name="NAME", model_file="m.json", model_sha256="0" * 64,
                                           versions={"cdsp": "0", "casadi": "0"}))  # fmt: skip
    assert "certified region: global" in text and "V(x) = (x - goal)^T M(z) (x - goal) <= level" not in text
