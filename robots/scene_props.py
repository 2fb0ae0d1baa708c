"""The objects of a demo's scene: a table and what the task handles, placed from where the demo played it.

Each prop is a meshcat primitive (a box or a cylinder) of its own colour (:data:`PROP_COLORS`).
They are placed from the start and goal poses of the gripper as the demo played them, that is
after its placement (:mod:`robots.placement`, ``--place``): the props follow the motion
wherever the demo put it. One set per kind of task (:data:`KINDS`):

- ``pour``: a bottle in the gripper (upright at the start, held by its top) and a cup on
  the table under the bottle's mouth at the goal;
- ``pick_and_place``: a box in the gripper, carried from the start to the goal;
- ``insert_wire``: a wire along the tool axis, its end :data:`WIRE_OUT` past the gripper, and a
  socket at the goal, its hole along the goal's tool axis with the wire end
  :data:`WIRE_INSERTION` in;
- ``shelf`` (the robottasks ``bottle2shelf`` recordings): a bottle in the gripper and a shelf
  board under it at the goal, on two posts when it is above the table;

and a table whose top is at the lowest of them (the carried object at the start stands on
it). A carried prop moves with the gripper (:attr:`Prop.grip`); the others stay put.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.spaces import quaternion as quat

#: The prop sets, by kind of task.
KINDS = ("pour", "pick_and_place", "insert_wire", "shelf")

#: Colours (0xRRGGBB): none of them is a colour of the lines (robots.viewer.COLORS) or of the robots.
PROP_COLORS = {
    "table": 0xD8C9A8,
    "bottle": 0x9B30FF,
    "cup": 0xFFD700,
    "box": 0x8C564B,
    "wire": 0xE377C2,
    "socket": 0x17BECF,
    "shelf": 0x5B3A29,
}

BOTTLE = (0.20, 0.035)  # length, radius [m]
CUP = (0.09, 0.045)
BOX = (0.05, 0.05, 0.05)
WIRE = (0.14, 0.006)
SOCKET = (0.08, 0.08, 0.06)  # the last along the hole
SHELF = (0.30, 0.22, 0.02)
#: How much of a carried object's top the fingers hold [m].
GRASP = 0.02
#: How far the wire end sticks out past the gripper, and how deep it goes into the socket [m].
WIRE_OUT, WIRE_INSERTION = 0.04, 0.04
TABLE_THICKNESS, TABLE_MARGIN = 0.03, 0.1

# Task or recording names -> prop set, first match wins (bottle2shelf is a shelf, openbox a box).
_KEYWORDS = (("shelf", "shelf"), ("pour", "pour"), ("insert", "insert_wire"), ("wire", "insert_wire"),
             ("pick", "pick_and_place"), ("place", "pick_and_place"), ("box", "pick_and_place"))  # fmt: skip


@dataclasses.dataclass(frozen=True, eq=False)
class Prop:
    """One object of the scene.

    Attributes:
        name: ``table``, ``bottle``, ... (its meshcat path is ``props/<name>``).
        shape: ``"box"`` or ``"cylinder"`` (axis along its local z).
        size: a box's ``(x, y, z)``, a cylinder's ``(length, radius)`` [m].
        color: 0xRRGGBB.
        pose: shape (4, 4), where it is when the scene opens (a carried prop: at the start).
        grip: shape (4, 4), its pose in the gripper frame while carried; None: it stays put.
    """

    name: str
    shape: str
    size: tuple[float, ...]
    color: int
    pose: np.ndarray
    grip: np.ndarray | None = None

    @property
    def carried(self) -> bool:
        """Whether it moves with the gripper."""
        return self.grip is not None

    def corners(self, pose: np.ndarray | None = None) -> np.ndarray:
        """The corners of its bounding box at ``pose`` (default :attr:`pose`), shape (8, 3) [m]."""
        if self.shape == "box":
            half = np.asarray(self.size, dtype=np.float64) / 2.0
        else:  # (length, radius): the radius on each side of the axis, half the length along it
            half = np.array([self.size[1], self.size[1], self.size[0] / 2.0], dtype=np.float64)
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        pose = self.pose if pose is None else pose
        return (signs * half) @ pose[:3, :3].T + pose[:3, 3]


def kind_of(*names: str | None) -> str | None:
    """The prop set (one of :data:`KINDS`) of the first name with a task's keyword, or None.

    ``kind_of("bottle2shelf", "pick_and_place")`` is ``"shelf"``, ``kind_of("pouring")`` is
    ``"pour"``, ``kind_of("sshape")`` is None (no props).
    """
    for name in names:
        low = (name or "").lower()
        for keyword, kind in _KEYWORDS:
            if keyword in low:
                return kind
    return None


def _pose(position: Any, rotation: np.ndarray | None = None) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = np.eye(3) if rotation is None else rotation
    matrix[:3, 3] = np.asarray(position, dtype=np.float64)
    return matrix


def _heading(rotation: np.ndarray) -> np.ndarray:
    """A turn about the vertical only, along the gripper's x axis (its y axis when x is vertical)."""
    axis = rotation[:, 0] if np.hypot(*rotation[:2, 0]) > 0.2 else rotation[:, 1]
    yaw = float(np.arctan2(axis[1], axis[0]))
    return quat.to_matrix(quat.from_rotation_vector([0.0, 0.0, yaw]))


def _upright(gripper: np.ndarray, height: float) -> np.ndarray:
    """The pose in the gripper frame of an object standing upright at the start, its top :data:`GRASP` in the fingers."""
    center = gripper[:3, 3] - np.array([0.0, 0.0, height / 2.0 - GRASP])
    return np.linalg.inv(gripper) @ _pose(center, _heading(gripper[:3, :3]))


def _carried(name: str, shape: str, size: tuple[float, ...], gripper: np.ndarray, local: np.ndarray) -> Prop:
    """A prop at ``gripper @ local`` (its pose in the gripper frame), carried."""
    return Prop(name, shape, size, PROP_COLORS[name], gripper @ local, grip=local)


def task_props(kind: str | None, start: tuple[Any, Any], goal: tuple[Any, Any]) -> list[Prop]:
    """The props of a task (see the module docstring), the table last.

    Args:
        kind: one of :data:`KINDS` (:func:`kind_of`), or None: no props.
        start: the gripper's start pose ``(position (3,) [m], quaternion (4,) wxyz)`` as played.
        goal: its goal pose.

    Raises:
        ParameterError: an unknown kind.
    """
    if kind is None:
        return []
    if kind not in KINDS:
        raise ParameterError(f"unknown prop set {kind!r}; choose one of: {', '.join(KINDS)}")
    start_pose = _pose(start[0], quat.to_matrix(quat.check_unit(start[1], "start quaternion")))
    goal_pose = _pose(goal[0], quat.to_matrix(quat.check_unit(goal[1], "goal quaternion")))
    mounted: list[Prop] = []
    if kind in ("pour", "shelf"):
        carried = _carried("bottle", "cylinder", BOTTLE, start_pose, _upright(start_pose, BOTTLE[0]))
    elif kind == "pick_and_place":
        carried = _carried("box", "box", BOX, start_pose, _upright(start_pose, BOX[2]))
    else:  # the wire lies along the tool axis, its end WIRE_OUT past the gripper
        carried = _carried("wire", "cylinder", WIRE, start_pose, _pose([0.0, 0.0, WIRE_OUT - WIRE[0] / 2.0]))
        depth = SOCKET[2] / 2.0 + WIRE_OUT - WIRE_INSERTION
        mounted.append(Prop("socket", "box", SOCKET, PROP_COLORS["socket"], goal_pose @ _pose([0.0, 0.0, depth])))
    at_goal = goal_pose @ carried.grip
    if kind == "shelf":  # the board's top under the bottle at the goal
        board_top = float(carried.corners(at_goal)[:, 2].min())
        center = [at_goal[0, 3], at_goal[1, 3], board_top - SHELF[2] / 2.0]
        mounted.append(Prop("shelf", "box", SHELF, PROP_COLORS["shelf"], _pose(center, _heading(goal_pose[:3, :3]))))
    top = float(min(p.corners()[:, 2].min() for p in [carried, *mounted]))
    standing: list[Prop] = []
    if kind == "pour":  # the cup on the table under the bottle's mouth at the goal
        mouth = at_goal @ np.array([0.0, 0.0, BOTTLE[0] / 2.0, 1.0])
        cup = _pose([mouth[0], mouth[1], top + CUP[0] / 2.0], _heading(goal_pose[:3, :3]))
        standing.append(Prop("cup", "cylinder", CUP, PROP_COLORS["cup"], cup))
    if kind == "shelf":
        standing += _shelf_posts(mounted[-1], top)
    props = [carried, *mounted, *standing]
    return props + [_table(props, [start_pose[:3, 3], goal_pose[:3, 3]], top)]


def _shelf_posts(board: Prop, table_top: float) -> list[Prop]:
    """Two posts from the table up to the board's ends (none when the board is on the table)."""
    height = float(board.corners()[:, 2].min()) - table_top
    if height < 0.02:
        return []
    posts = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        local = _pose([sign * (SHELF[0] / 2.0 - 0.01), 0.0, -SHELF[2] / 2.0 - height / 2.0])
        pose = board.pose @ local
        posts.append(Prop(f"shelf_post_{side}", "box", (0.02, SHELF[1], height), PROP_COLORS["shelf"], pose))
    return posts


def _table(props: Sequence[Prop], points: Sequence[np.ndarray], top: float) -> Prop:
    """A slab whose top is at ``top`` [m], under the props and the gripper's start and goal."""
    xy = np.vstack([p.corners()[:, :2] for p in props] + [np.asarray(points)[:, :2]])
    low, high = xy.min(axis=0) - TABLE_MARGIN, xy.max(axis=0) + TABLE_MARGIN
    size = (float(high[0] - low[0]), float(high[1] - low[1]), TABLE_THICKNESS)
    center = [(low[0] + high[0]) / 2.0, (low[1] + high[1]) / 2.0, top - TABLE_THICKNESS / 2.0]
    return Prop("table", "box", size, PROP_COLORS["table"], _pose(center))
