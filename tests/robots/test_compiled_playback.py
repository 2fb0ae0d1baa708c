"""The control tick on the compiled field (``--compiled``): the same closed loop as on the Python field.

The compiled field is untimed (the export writes the fields, not the time laws). The timed
tick runs the time law in Python around it (``cdsp.export.compiled_primitive``: the primitive
whose field evaluations call the library), which is the timed primitive itself: the law is a
positive factor computed from the field's values and its constant metric, plus a pull towards
reproductions of the same field, so evaluating the field in C changes nothing but rounding.
With ``--untimed-field`` the compiled pose twist is one C call. The draw field's 2-D primitive
is compiled inside the Python plane and held-orientation adapters. Either way the closed loop
takes the Python run's joint path, to rounding, pushes and goal changes included.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.export import (
    CompiledPoseField,
    compile_primitive,
    compiled_primitive,
    position_field,
)
from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots.demos.pose_task import DATA_DIR, read_demonstrations
from robots.fields import (
    HeldOrientation,
    PlanarField,
    TaskSpaceField,
    certified_region_mask,
)
from robots.playback import GoalChange, Push, play, reach


@pytest.fixture(scope="module")
def pick_and_place(fast_fit, c_compiler):
    demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
    primitive = fit_pose(demos, **fast_fit)
    library = compile_primitive(primitive)
    return demos, primitive, CompiledPoseField(library), compiled_primitive(library, primitive)


def test_the_compiled_pose_field_is_a_task_space_field_with_the_same_twist(pick_and_place):
    demos, primitive, compiled, _ = pick_and_place
    assert isinstance(compiled, TaskSpaceField)
    for p, q in zip(demos[0].position[::50], demos[0].quaternion[::50], strict=True):
        for found, expected in zip(compiled.twist(p, q), primitive.twist(p, q), strict=True):
            np.testing.assert_allclose(found, expected, rtol=1e-12, atol=1e-15)
    assert certified_region_mask(compiled, demos[0].position[:3]) is None  # a constant metric: certified everywhere


@pytest.mark.parametrize("timed", [True, False], ids=["timed", "untimed-field"])
@pytest.mark.parametrize("event", ["push", "goal_change"])
def test_playback_on_the_compiled_pose_field_takes_the_python_path(arm, pick_and_place, event, timed):
    """Timed: the primitive on the compiled field against the Python primitive; untimed: the compiled twist against the Python twist."""
    demos, primitive, compiled, timed_compiled = pick_and_place
    start = reach(arm, demos[0].start_position, demos[0].start_quaternion)
    turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.1]), primitive.goal_quaternion)
    events = {"push": [Push(1.5, gripper_displacement=[0.0, 0.06, 0.08])],
              "goal_change": [GoalChange(1.5, position=primitive.goal_position + [-0.03, -0.04, 0.0], quaternion=turned)]}
    python = play(arm, primitive, start.q[-1], events=events[event], timed=timed)
    fast = play(arm, timed_compiled if timed else compiled, start.q[-1], events=events[event], timed=timed)
    assert python.timed == fast.timed == timed
    assert fast.converged and fast.status == python.status and len(fast.t) == len(python.t)
    np.testing.assert_allclose(fast.q, python.q, rtol=0, atol=1e-9)
    assert fast.limit_violations(atol=0.0) == []


def test_the_compiled_pose_field_alone_has_no_clock(arm, pick_and_place):
    """The compiled field is untimed: played as it is, the tick evaluates its twist (report.timed False) even when asked for timed."""
    demos, _, compiled, _ = pick_and_place
    start = reach(arm, demos[0].start_position, demos[0].start_quaternion)
    assert not play(arm, compiled, start.q[-1], duration=0.2, stop_when_converged=False).timed


def test_the_draw_field_on_a_compiled_primitive(arm, sshape_demos, fast_fit, c_compiler):
    import cdsp

    primitive = cdsp.fit(sshape_demos, **fast_fit)
    plane = PlanarField(primitive, [0.6, -0.3, -0.1], [[0.0, 1.0], [-1.0, 0.0], [0.0, 0.0]], scale=1e-3)
    compiled = PlanarField(position_field(compile_primitive(primitive)), plane.origin, plane.axes, scale=1e-3)
    held = quat.from_rotation_vector([np.pi, 0.0, 0.0])
    start = plane.to_world(sshape_demos[0].start)
    for field in (compiled, compiled.with_goal(plane.goal + [0.02, 0.01, 0.0])):
        twin = plane if field is compiled else plane.with_goal(plane.goal + [0.02, 0.01, 0.0])
        np.testing.assert_allclose(HeldOrientation(field, held).twist(start, held)[0],
                                   HeldOrientation(twin, held).twist(start, held)[0], rtol=1e-12)  # fmt: skip


def test_cdsp_play_compiled_says_where_the_time_law_runs(pick_and_place, tmp_path, capsys):
    """--compiled: the timed primitive on the compiled field (the law in Python); with --untimed-field the field alone."""
    import cdsp
    from cdsp.cli import main

    _, primitive, _, _ = pick_and_place
    model = cdsp.save(primitive, tmp_path / "pick.json")
    assert main(["play", str(model), "--compiled", "--duration", "12"]) == 0
    out = capsys.readouterr().out
    assert "(FK + timed primitive + IK)" in out and "the time law and the rollout step in Python around it" in out
    assert main(["play", str(model), "--compiled", "--untimed-field", "--duration", "12"]) == 0
    out = capsys.readouterr().out
    assert "(FK + untimed field + IK)" in out and "the untimed field alone" in out
