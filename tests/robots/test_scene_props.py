"""robots.scene_props: each task's props stand where the task's start and goal are, as the demo placed them."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.exceptions import ParameterError
from cdsp.spaces import quaternion as quat
from robots.placement import Placement
from robots.scene_props import (
    BOTTLE,
    GRASP,
    KINDS,
    PROP_COLORS,
    WIRE_INSERTION,
    WIRE_OUT,
    kind_of,
    task_props,
)
from robots.synthetic_tasks import TASKS
from robots.viewer import COLORS


def _key_poses(arm, task):
    """The task's start and goal gripper poses in the arm's workspace (what the shipped recordings hold)."""
    key = TASKS[task]
    return arm.task_pose(key.positions[0], key.quaternions[0]), arm.task_pose(key.positions[-1], key.quaternions[-1])


def _gripper(pose):
    matrix = np.eye(4)
    matrix[:3, :3] = quat.to_matrix(pose[1])
    matrix[:3, 3] = pose[0]
    return matrix


def _by_name(props):
    return {p.name: p for p in props}


def test_kinds_come_from_task_and_recording_names():
    """A recording's name wins over the task's: bottle2shelf is a shelf, pouring a pour, openbox a box; else none."""
    assert kind_of("bottle2shelf", "pick_and_place") == "shelf"
    assert kind_of("pouring", "insert_wire") == "pour"
    assert kind_of("openbox") == "pick_and_place"
    assert kind_of(None, "insert_wire") == "insert_wire"
    assert kind_of("Sshape") is None and task_props(None, None, None) == []
    with pytest.raises(ParameterError, match="unknown prop set"):
        task_props("juggle", (np.zeros(3), quat.IDENTITY), (np.ones(3), quat.IDENTITY))


def test_prop_colours_are_distinct_and_not_the_lines():
    """Every prop has its own colour, none of the line colours (robots.viewer.COLORS)."""
    assert len(set(PROP_COLORS.values())) == len(PROP_COLORS)
    assert not set(PROP_COLORS.values()) & set(COLORS.values())


@pytest.mark.parametrize("kind", KINDS)
def test_the_table_carries_every_prop(arm, kind):
    """The table's top is at the lowest prop's bottom, under the start and goal, and nothing sinks into it."""
    task = {"shelf": "pour"}.get(kind, kind)
    start, goal = _key_poses(arm, task)
    props = _by_name(task_props(kind, start, goal))
    table = props.pop("table")
    top = table.corners()[:, 2].max()
    lowest = min(p.corners()[:, 2].min() for p in props.values())
    assert lowest == pytest.approx(top, abs=1e-9)
    low, high = table.corners()[:, :2].min(axis=0), table.corners()[:, :2].max(axis=0)
    for point in [start[0], goal[0], *(p.pose[:3, 3] for p in props.values())]:
        assert np.all(low < point[:2]) and np.all(point[:2] < high)


def test_pour_bottle_in_the_gripper_and_cup_under_its_mouth(arm):
    """The bottle stands upright at the start with its top in the fingers and is carried; the cup stands on
    the table under the bottle's mouth at the goal."""
    start, goal = _key_poses(arm, "pour")
    props = _by_name(task_props("pour", start, goal))
    bottle, cup, table = props["bottle"], props["cup"], props["table"]
    assert bottle.carried and not cup.carried and not table.carried
    np.testing.assert_allclose(bottle.pose, _gripper(start) @ bottle.grip, atol=1e-12)
    np.testing.assert_allclose(bottle.pose[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)  # upright
    assert bottle.corners()[:, 2].max() == pytest.approx(start[0][2] + GRASP)
    mouth = _gripper(goal) @ bottle.grip @ [0.0, 0.0, BOTTLE[0] / 2.0, 1.0]
    np.testing.assert_allclose(cup.pose[:2, 3], mouth[:2], atol=1e-12)
    assert cup.corners()[:, 2].min() == pytest.approx(table.corners()[:, 2].max())


def test_pick_and_place_box_goes_from_the_start_to_the_goal(arm):
    """The box is carried: at the start it is where the gripper picks it, at the goal where it puts it down."""
    start, goal = _key_poses(arm, "pick_and_place")
    box = _by_name(task_props("pick_and_place", start, goal))["box"]
    assert box.carried and box.shape == "box"
    at_goal = _gripper(goal) @ box.grip
    assert np.linalg.norm(at_goal[:3, 3] - goal[0]) < 0.05 and np.linalg.norm(box.pose[:3, 3] - start[0]) < 0.05


def test_insert_wire_ends_inside_the_socket(arm):
    """At the goal the wire's end is WIRE_INSERTION deep in the socket, along the socket's (the goal's tool) axis."""
    start, goal = _key_poses(arm, "insert_wire")
    props = _by_name(task_props("insert_wire", start, goal))
    wire, socket = props["wire"], props["socket"]
    gripper = _gripper(goal)
    tip = gripper @ [0.0, 0.0, WIRE_OUT, 1.0]
    np.testing.assert_allclose(socket.pose[:3, 2], gripper[:3, 2], atol=1e-12)  # the hole along the tool axis
    entrance = socket.pose @ [0.0, 0.0, -socket.size[2] / 2.0, 1.0]
    assert (tip - entrance)[:3] @ socket.pose[:3, 2] == pytest.approx(WIRE_INSERTION)
    np.testing.assert_allclose((gripper @ wire.grip)[:3, 2], gripper[:3, 2], atol=1e-12)  # along the tool


def test_shelf_board_under_the_bottle_at_the_goal(arm):
    """bottle2shelf: the board's top is at the bottle's bottom at the goal, on posts down to the table."""
    start, goal = _key_poses(arm, "pour")
    props = _by_name(task_props("shelf", start, goal))
    bottle, board, table = props["bottle"], props["shelf"], props["table"]
    at_goal = _gripper(goal) @ bottle.grip
    assert board.corners()[:, 2].max() == pytest.approx(bottle.corners(at_goal)[:, 2].min())
    for side in ("left", "right"):
        post = props[f"shelf_post_{side}"]
        assert post.corners()[:, 2].min() == pytest.approx(table.corners()[:, 2].max())


@pytest.mark.parametrize("kind", KINDS)
def test_props_follow_the_placement(arm, kind):
    """Start and goal moved by a placement (a turn about the vertical and a shift): every prop but the table moves with them."""
    task = {"shelf": "pour"}.get(kind, kind)
    start, goal = _key_poses(arm, task)
    placement = Placement(np.array([0.5, -0.1, 0.05]), yaw=np.radians(40.0), anchor=goal[0])
    moved = [(placement.apply_position(p), placement.apply_quaternion(q)) for p, q in (start, goal)]
    before, after = _by_name(task_props(kind, start, goal)), _by_name(task_props(kind, *moved))
    turn = quat.to_matrix(placement.rotation)
    for name, prop in before.items():
        if name == "table":  # its top follows (only the start's height changed), its outline is axis-aligned
            continue
        np.testing.assert_allclose(after[name].pose[:3, 3], placement.apply_position(prop.pose[:3, 3]), atol=1e-9)
        np.testing.assert_allclose(after[name].pose[:3, :3], turn @ prop.pose[:3, :3], atol=1e-9)


def test_a_cylinders_corners_bound_its_radius():
    """A cylinder (length, radius) spans its radius on each side of its axis, half its length along it."""
    from robots.scene_props import Prop

    length, radius = 0.2, 0.035
    corners = Prop("bottle", "cylinder", (length, radius), PROP_COLORS["bottle"], np.eye(4)).corners()
    np.testing.assert_allclose(corners.max(axis=0), [radius, radius, length / 2.0])
    np.testing.assert_allclose(corners.min(axis=0), [-radius, -radius, -length / 2.0])
    lying = np.eye(4)
    lying[:3, :3] = quat.to_matrix(quat.from_rotation_vector([np.pi / 2.0, 0.0, 0.0]))  # its axis along -y
    lowest = Prop("bottle", "cylinder", (length, radius), PROP_COLORS["bottle"], lying).corners()[:, 2].min()
    assert lowest == pytest.approx(-radius)  # a bottle lying on its side touches the table with its radius
