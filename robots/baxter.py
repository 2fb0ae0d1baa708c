"""Baxter: one arm of the URDF shipped by example-robot-data, an :class:`robots.arm.Arm`.

The URDF (``baxter_description/urdf/baxter.urdf``) has 19 joints: ``head_pan``, 7 per arm
(``s0 s1 e0 e1 w0 w1 w2``) and 2 gripper fingers per arm. A :class:`BaxterArm` keeps the 7
joints of one arm and locks every other joint (head, fingers, the other arm) at a fixed
posture, so its configuration is a vector of 7 joint angles [rad]. Its description is
``robots.arms.ARM_DESCRIPTIONS["baxter_right"]`` (or ``"baxter_left"``).

Limits: position and velocity limits come from the URDF for the arm joints. ``head_pan``'s
URDF limits are nonsense (velocity 10000 rad/s); it is locked at 0 here. The URDF has no
acceleration limits: :data:`DEFAULT_ACCELERATION_LIMITS` are chosen defaults (see there),
overridable per arm.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cdsp.exceptions import ParameterError
from robots.arm import Arm, quaternion_from_rotation, urdf_path
from robots.arms import (
    _BAXTER_ACCELERATION,
    _BAXTER_JOINTS,
    _UNTUCKED,
    ARM_DESCRIPTIONS,
)
from robots.limits import JointLimits

__all__ = [
    "ARMS",
    "ARM_JOINTS",
    "DEFAULT_ACCELERATION_LIMITS",
    "GRIPPER_FRAMES",
    "UNTUCKED",
    "BaxterArm",
    "JointLimits",
    "baxter_urdf_path",
    "quaternion_from_rotation",
]

#: The arms of Baxter.
ARMS = ("left", "right")

#: Joint name suffixes of one arm, from the shoulder to the wrist (``right_s0``, ...).
ARM_JOINTS = _BAXTER_JOINTS

#: Baxter's "untucked" posture (Rethink's ``tuck_arms.py -u``), the default neutral posture
#: and the default null-space posture of the IK [rad], in :data:`ARM_JOINTS` order.
UNTUCKED = _UNTUCKED

#: Acceleration limits [rad/s^2] used when none are given. The URDF has none; these are
#: chosen: about 2.7x the velocity limit per second, so that each joint reaches its
#: velocity limit in roughly 0.4 s (shoulder and elbow: 1.5 rad/s -> 4 rad/s^2; wrist:
#: 4 rad/s -> 8 rad/s^2), which is gentle for a series-elastic arm.
DEFAULT_ACCELERATION_LIMITS = _BAXTER_ACCELERATION

#: The end-effector frames a user usually wants, per arm (``{arm}`` is replaced).
GRIPPER_FRAMES = ("{arm}_gripper", "{arm}_endpoint", "{arm}_hand")

_URDF = ARM_DESCRIPTIONS["baxter_right"].urdf


def baxter_urdf_path() -> tuple[Path, Path]:
    """Locate Baxter's URDF in the installed example-robot-data package (:func:`robots.arm.urdf_path`).

    Returns:
        ``(urdf, package_dir)``: the URDF file and the folder that resolves its
        ``package://example-robot-data/...`` mesh references.

    Raises:
        MissingExtraError: example-robot-data is not installed (the message says how to install it).
    """
    return urdf_path(_URDF)


def _check_arm(arm: str) -> str:
    if arm not in ARMS:
        raise ParameterError(f"unknown arm {arm!r}; valid arms: {', '.join(ARMS)}")
    return arm


class BaxterArm(Arm):
    """One arm of Baxter as a 7-joint Pinocchio model, with its gripper frame and limits.

    Every joint not on the arm is locked: ``head_pan`` at 0, the fingers at 0 (closed), the
    other arm at ``other_arm_posture`` (default: untucked). Its :attr:`neutral` posture is the
    untucked one; :attr:`full_model` has all 19 joints.

    Args:
        arm: ``"left"`` or ``"right"``.
        frame: the controlled frame; default ``"{arm}_gripper"`` (there is no ``right_hand``
            *gripper* frame in this URDF: ``right_hand`` is the wrist flange link).
        velocity_limits: shape (7,) [rad/s]; default the URDF's (1.5 for s0-e1, 4.0 for w0-w2).
        acceleration_limits: shape (7,) [rad/s^2]; default :data:`DEFAULT_ACCELERATION_LIMITS`.
        other_arm_posture: shape (7,) [rad] for the locked arm.

    Raises:
        ParameterError: an unknown arm or frame (the message lists the valid names), or
            limits of the wrong shape.
        ModelFileError: the installed URDF does not give the arm joints in the expected order.
        MissingExtraError: example-robot-data is not installed.
    """

    def __init__(
        self,
        arm: str = "right",
        *,
        frame: str | None = None,
        velocity_limits: Sequence[float] | None = None,
        acceleration_limits: Sequence[float] | None = None,
        other_arm_posture: Sequence[float] | None = None,
    ) -> None:
        self._arm = _check_arm(arm)
        locked = None
        if other_arm_posture is not None:
            posture = np.asarray(other_arm_posture, dtype=np.float64)
            if posture.shape != (7,) or not np.all(np.isfinite(posture)):
                raise ParameterError(f"other_arm_posture must be a finite vector of shape (7,), got {posture.shape}")
            other = "left" if arm == "right" else "right"
            locked = dict(zip((f"{other}_{j}" for j in ARM_JOINTS), posture.tolist(), strict=True))
        super().__init__(ARM_DESCRIPTIONS[f"baxter_{arm}"], frame=frame, velocity_limits=velocity_limits,
                         acceleration_limits=acceleration_limits, locked_posture=locked)  # fmt: skip

    def _check_frame(self, name: str) -> int:
        valid = self.arm_frames()
        if name not in valid:
            usual = [f.format(arm=self._arm) for f in GRIPPER_FRAMES]
            raise ParameterError(
                f"unknown frame {name!r} for Baxter's {self._arm} arm; gripper frames: {', '.join(usual)}; "
                f"all {len(valid)} frames on this arm: {', '.join(valid)}"
            )
        return self._model.getFrameId(name)

    @property
    def arm(self) -> str:
        """``"left"`` or ``"right"``."""
        return self._arm

    def __repr__(self) -> str:
        return f"BaxterArm(arm={self._arm!r}, frame={self._frame_name!r})"
