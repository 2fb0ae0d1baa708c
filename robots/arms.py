"""The arms robots/ can play on: one :class:`ArmDescription` per arm, read by :class:`robots.arm.Arm`.

Every arm comes from the PyPI package ``example-robot-data`` (6.0.0: URDF and meshes under the
cmeel prefix's ``share/example-robot-data/robots/``, no Python loader, nothing downloaded).
What the URDF does not say, a description adds, each with its source:

- ``--robot baxter``: ``baxter_description/urdf/baxter.urdf``, the right arm (``--arm left``: the
  left one), joints ``right_s0`` ... ``right_w2`` (7; head, fingers and the other arm locked),
  frame ``right_gripper``;
- ``--robot panda``: ``panda_description/urdf/panda.urdf``, joints ``panda_joint1`` ...
  ``panda_joint7`` (the fingers locked at 0), frame ``panda_hand_tcp``;
- ``--robot ur5``: ``ur_description/urdf/ur5_robot.urdf`` (every joint within +-2 pi, the
  hardware's +-360 degrees, the elbow within +-pi; ``ur5_joint_limited_robot.urdf`` keeps every
  joint within +-pi for planners that want one IK solution, and stalls the real pouring
  recording with ``wrist_3_joint`` at its limit), joints ``shoulder_pan_joint`` ...
  ``wrist_3_joint`` (6), frame ``tool0``.

Frames (checked by loading the URDFs with Pinocchio): Panda's ``panda_hand_tcp`` is the point
between the fingertips, 0.1034 m beyond ``panda_hand`` (the SRDF's ``end_effector``); UR5's
``tool0`` is the tool flange (z out of the flange; ``ee_link`` is the older frame with x
out of the flange). Every controlled frame has its z axis along the approach direction.

Acceleration limits: none of these URDFs has any. Panda: Franka's documented joint limits
(FCI "Robot and interface specifications", libfranka ``kMaxJointAcceleration``); UR5: Universal
Robots publishes none (the joints are torque-limited), so the 5 rad/s^2 that Universal
Robots' MoveIt configuration (``ur_moveit_config/config/joint_limits.yaml``) sets for every
joint; Baxter: chosen (see :data:`robots.baxter.DEFAULT_ACCELERATION_LIMITS`). They only
matter to toppra's retiming (:mod:`robots.retiming`); the control tick limits velocities.

Task workspace: the demos' tasks (the draw demo's table, the pose demos' key poses and
recordings in ``robots/demos/data``) are written in one *reference* frame: Baxter's base
frame, in front of its right arm, around :data:`REFERENCE_ORIGIN`, with the gripper pointing
down as :data:`REFERENCE_DOWN`. Each arm's :class:`TaskWorkspace` says where that reference
goes in its own base frame: ``p' = origin + scale (p - REFERENCE_ORIGIN)`` (no rotation), and
orientations keep their world-frame turns relative to the arm's own down-pointing tool
(:meth:`robots.arm.Arm.task_pose`). The origins were chosen so that every demo's task lies
within reach, away from the joint limits, with the tool pointing down at the start.

This module imports nothing heavy: the command line reads the robot names from it while
building its parser.
"""

from __future__ import annotations

import dataclasses

from cdsp.exceptions import ParameterError

#: Centre of the demos' reference tasks [m], in Baxter's base frame (in front of its right arm).
REFERENCE_ORIGIN = (0.65, -0.30, 0.0)

#: The reference tasks' "tool pointing down" orientation (w, x, y, z): Baxter's right gripper
#: at its untucked posture, turned (least rotation) so that its z axis points down.
REFERENCE_DOWN = (0.0, -0.14082585, 0.99003438, 0.0)


@dataclasses.dataclass(frozen=True)
class TaskWorkspace:
    """Where the demos' reference tasks go for one arm (see the module docstring).

    Attributes:
        origin: where :data:`REFERENCE_ORIGIN` goes [m], in the arm's base frame.
        scale: factor on distances from it (1: the tasks at their recorded size).
    """

    origin: tuple[float, float, float]
    scale: float = 1.0


@dataclasses.dataclass(frozen=True)
class ArmDescription:
    """One arm of a robot of example-robot-data, with what its URDF does not say.

    Attributes:
        name: the arm's name (``baxter_right``, ``panda``, ``ur5``).
        robot: the ``--robot`` name.
        side: ``"right"`` or ``"left"`` on a two-armed robot, else None.
        title: for messages, e.g. ``"Baxter's right arm"``.
        urdf: the URDF, relative to ``example-robot-data/robots/``.
        joints: the controlled joints, base to tip (every other joint is locked).
        frame: the controlled frame (default).
        frames: the frames a user usually wants (listed when a frame name is wrong).
        neutral: the neutral posture [rad] (start of the approach, null-space posture of the IK).
        neutral_source: where it comes from.
        acceleration: acceleration limits [rad/s^2], one per joint.
        acceleration_source: where they come from.
        locked: ``(joint, value)`` for locked joints not at 0 [rad or m].
        workspace: where the demos' reference tasks go.
        camera: the scene camera's position [m] in the base frame (it looks at the origin).
        color: 0xRRGGBB of links whose URDF gives no material (Pinocchio's 0.9 grey), or None.
    """

    name: str
    robot: str
    side: str | None
    title: str
    urdf: str
    joints: tuple[str, ...]
    frame: str
    frames: tuple[str, ...]
    neutral: tuple[float, ...]
    neutral_source: str
    acceleration: tuple[float, ...]
    acceleration_source: str
    locked: tuple[tuple[str, float], ...] = ()
    workspace: TaskWorkspace = TaskWorkspace(REFERENCE_ORIGIN)
    camera: tuple[float, float, float] = (1.7, 0.8, 0.8)
    color: int | None = None

    def __post_init__(self) -> None:
        n = len(self.joints)
        if len(self.neutral) != n or len(self.acceleration) != n:
            raise ParameterError(f"arm {self.name}: neutral and acceleration need {n} values, one per joint")


_BAXTER_JOINTS = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")
#: Baxter's "untucked" posture (Rethink's ``tuck_arms.py -u``) [rad], s0 ... w2.
_UNTUCKED = {
    "right": (0.08, -1.0, 1.19, 1.94, -0.67, 1.03, 0.50),
    "left": (-0.08, -1.0, -1.19, 1.94, 0.67, 1.03, -0.50),
}
_BAXTER_ACCELERATION = (4.0, 4.0, 4.0, 4.0, 8.0, 8.0, 8.0)


def _baxter(side: str) -> ArmDescription:
    other = "left" if side == "right" else "right"
    return ArmDescription(
        name=f"baxter_{side}", robot="baxter", side=side, title=f"Baxter's {side} arm",
        urdf="baxter_description/urdf/baxter.urdf",
        joints=tuple(f"{side}_{j}" for j in _BAXTER_JOINTS),
        frame=f"{side}_gripper", frames=(f"{side}_gripper", f"{side}_endpoint", f"{side}_hand"),
        neutral=_UNTUCKED[side], neutral_source="Rethink's untucked posture (tuck_arms.py -u)",
        acceleration=_BAXTER_ACCELERATION,
        acceleration_source="chosen: each joint reaches its URDF velocity limit in about 0.4 s",
        locked=tuple(zip((f"{other}_{j}" for j in _BAXTER_JOINTS), _UNTUCKED[other], strict=True)),
        # The left arm's tasks: the reference moved to the left (not mirrored: a mirror is no rigid motion).
        workspace=TaskWorkspace(REFERENCE_ORIGIN if side == "right" else (0.65, 0.30, 0.0)),
    )  # fmt: skip


#: Every arm, by name.
ARM_DESCRIPTIONS: dict[str, ArmDescription] = {
    "baxter_right": _baxter("right"),
    "baxter_left": _baxter("left"),
    "panda": ArmDescription(
        name="panda", robot="panda", side=None, title="the Franka Panda",
        urdf="panda_description/urdf/panda.urdf",
        joints=tuple(f"panda_joint{k}" for k in range(1, 8)),
        frame="panda_hand_tcp", frames=("panda_hand_tcp", "panda_hand", "panda_link8"),
        neutral=(0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398),
        neutral_source="the 'default' group state of example-robot-data's panda.srdf (Franka's ready pose)",
        acceleration=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
        acceleration_source="Franka's documented joint acceleration limits (FCI robot and interface specifications)",
        workspace=TaskWorkspace((0.45, 0.0, 0.25)),
        camera=(1.5, 0.9, 0.9), color=0xE8E8E8,
    ),
    "ur5": ArmDescription(
        name="ur5", robot="ur5", side=None, title="the UR5",
        urdf="ur_description/urdf/ur5_robot.urdf",
        joints=("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                "wrist_3_joint"),
        frame="tool0", frames=("tool0", "ee_link", "wrist_3_link"),
        neutral=(0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0),
        neutral_source="chosen: upper arm up, forearm level, tool pointing down, wrist away from its singularity",
        acceleration=(5.0,) * 6,
        acceleration_source="none published (torque-limited joints): Universal Robots' MoveIt configuration's 5 rad/s^2",
        workspace=TaskWorkspace((0.45, 0.10, 0.20)),
        camera=(1.5, 0.9, 0.9), color=0x9FB4C7,
    ),
}  # fmt: skip

#: The ``--robot`` names, the default first.
ROBOT_NAMES = ("baxter", "panda", "ur5")

#: The arms of each robot (``--arm``); the first is the default. One-armed robots have none.
ROBOT_SIDES: dict[str, tuple[str, ...]] = {"baxter": ("right", "left"), "panda": (), "ur5": ()}


def robot_choices() -> str:
    """``baxter, panda, ur5``: the robot names, for messages."""
    return ", ".join(ROBOT_NAMES)


def description_of(robot: str, side: str | None = None) -> ArmDescription:
    """The description of ``robot``'s arm ``side`` (default: the robot's first arm).

    Raises:
        ParameterError: an unknown robot or arm (the message lists the choices, on one line).
    """
    if robot not in ROBOT_NAMES:
        raise ParameterError(f"unknown robot {robot!r}; choose one of: {robot_choices()}")
    sides = ROBOT_SIDES[robot]
    if not sides:
        if side is not None:
            raise ParameterError(f"the {robot} has one arm: --arm applies to {', '.join(r for r in ROBOT_NAMES if ROBOT_SIDES[r])} only")
        return ARM_DESCRIPTIONS[robot]
    side = sides[0] if side is None else side
    if side not in sides:
        raise ParameterError(f"unknown arm {side!r} of {robot}; valid arms: {', '.join(sides)}")
    return ARM_DESCRIPTIONS[f"{robot}_{side}"]
