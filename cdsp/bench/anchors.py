"""Peers' per-motion scores on LASA protocol all, for the benchmark's comparison figures.

Measured by an evaluator independent of cdsp on a machine of the same kind (2 cores), with this
benchmark's definitions (docs/benchmarks.md#metrics): reproduction by explicit Euler from each
demonstration's start at its mean dt, SEA in mm² averaged over the 7 demonstrations.

- LPV-DS: the Python ``lpvds`` package (DAMM clustering, cvxpy SDP), K 9-10, all 30 motions.
- Euclideanizing Flows (Rana et al., L4DC 2020): the authors' code on CPU, one thread, seed 0,
  300 epochs, on the twelve motions its authors report.
"""

from __future__ import annotations

#: SEA [mm²] of LPV-DS per LASA motion, protocol all.
LPV_DS_SEA: dict[str, float] = {
    "Angle": 165, "BendedLine": 518, "CShape": 174, "DoubleBendedLine": 753, "GShape": 909, "JShape": 74,
    "JShape_2": 709, "Khamesh": 76, "LShape": 66, "Leaf_1": 705, "Leaf_2": 138, "Line": 19, "Multi_Models_1": 46,
    "Multi_Models_2": 30, "Multi_Models_3": 153, "Multi_Models_4": 186, "NShape": 351, "PShape": 103,
    "RShape": 101, "Saeghe": 194, "Sharpc": 126, "Sine": 282, "Snake": 191, "Spoon": 79, "Sshape": 191,
    "Trapezoid": 71, "WShape": 503, "Worm": 34, "Zshape": 262, "heee": 471,
}  # fmt: skip

#: SEA [mm²] of Euclideanizing Flows on its twelve LASA motions, protocol all.
EUCLIDEANIZING_FLOWS_SEA: dict[str, float] = {
    "Angle": 124.0, "CShape": 162.2, "GShape": 189.0, "JShape": 82.6, "Khamesh": 70.6, "Leaf_2": 117.2,
    "Multi_Models_3": 45.1, "Sharpc": 119.8, "Snake": 140.0, "Sshape": 166.5, "WShape": 154.1, "Worm": 32.7,
}  # fmt: skip

#: The anchors drawn beside a protocol-all run: name -> per-motion SEA.
LASA_ALL_ANCHORS: dict[str, dict[str, float]] = {
    "LPV-DS": LPV_DS_SEA,
    "Euclideanizing Flows": EUCLIDEANIZING_FLOWS_SEA,
}
