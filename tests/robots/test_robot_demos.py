"""The matrix arm x demo x data of benchmarks/robot_demos.py (marked slow): every case converges or the placement explains it.

Each case is ``cdsp demo DEMO --robot ... --fast --no-html [--data FILE]`` on Baxter's right and left
arms, the Franka Panda and the UR5, with the demo's shipped data and (the pose demos) each recording
of ``../shared/data/robottasks`` (those cases are skipped, with a message, when it is absent). A case
passes when every run (plain, push, goal change) converged within 5 mm and 0.02 rad with every joint
limit kept at every tick, or when the placement refused it (exit 2) with its reasons.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "robot_demos.py"
_spec = importlib.util.spec_from_file_location("robot_demos", _SCRIPT)
robot_demos = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("robot_demos", robot_demos)
_spec.loader.exec_module(robot_demos)


def _params() -> list:
    out = [pytest.param(case, id=f"{case.arm}-{case.demo}-{case.data_name.split()[0]}") for case in robot_demos.cases()]
    if not robot_demos.shared_recordings():
        reason = f"{robot_demos.SHARED} is absent: the shared robottasks recordings are not on this machine (shipped data only)"
        out.append(pytest.param(None, id="shared-recordings", marks=pytest.mark.skip(reason=reason)))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("case", _params())
def test_every_demo_converges_or_is_explained_by_the_placement(case):
    record = robot_demos.run_case(case, fast=True)
    summary = {key: record[key] for key in ("command", "exit_code", "error", "placement", "runs")}
    assert record["verdict"] in ("OK", "explained"), summary
    if record["verdict"] == "explained":  # refused with the placement's reasons: exit 2, one line naming them
        assert record["exit_code"] == 2 and "cannot be placed" in record["error"] and "no candidate passed" in record["error"]
        return
    for name, run in record["runs"].items():
        assert run["converged"] and run["limit_violations"] == [], (name, run)
        assert run["final_position_error_mm"] < 5.0 and run["final_orientation_error_rad"] < 0.02, (name, run)
    if case.data is not None:  # placed by robots.placement, checked on the learned primitive's reproductions
        placement = record["placement"]
        assert placement["reachable"] and "learned primitive's reproduction" in placement["reason"], placement
