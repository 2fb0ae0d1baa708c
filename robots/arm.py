"""A generic arm: one arm of an example-robot-data URDF as a Pinocchio model, its frame and limits.

An :class:`Arm` is built from an :class:`robots.arms.ArmDescription` (Baxter's right or left arm,
the Franka Panda, the UR5: :data:`robots.arms.ARM_DESCRIPTIONS`; :func:`load_arm` by
``--robot`` name). It keeps the description's joints and locks every other joint (Baxter's
head and other arm, the Panda's fingers) at a fixed posture, so its configuration is a vector
of ``n_joints`` joint angles [rad] (7 for Baxter and the Panda, 6 for the UR5).

Files: the PyPI package ``example-robot-data`` (6.0.0) ships the URDFs and meshes under the
cmeel prefix's ``share/`` folder and has no Python loader; :func:`urdf_path` finds them there
(nothing is downloaded). Limits: position and velocity limits come from the URDF, the
acceleration limits (which no URDF here has) from the description, with their source.
"""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from cdsp.exceptions import MissingExtraError, ModelFileError, ParameterError
from cdsp.spaces import quaternion as quat
from robots._values import float_array
from robots.arms import (
    ARM_DESCRIPTIONS,
    REFERENCE_DOWN,
    REFERENCE_ORIGIN,
    ArmDescription,
    description_of,
)
from robots.limits import JointLimits

_INSTALL_HINT = "pip install 'cdsp[robots]' (or example-robot-data>=6.0 alone)"


def _cmeel_share_dirs() -> list[Path]:
    """Candidate ``share/`` folders of cmeel prefixes (where example-robot-data installs)."""
    candidates: list[Path] = []
    spec = importlib.util.find_spec("cmeel")
    roots = []
    if spec is not None and spec.submodule_search_locations:
        roots.append(Path(next(iter(spec.submodule_search_locations))).parent)
    spec = importlib.util.find_spec("pinocchio")
    if spec is not None and spec.origin:
        # .../site-packages/cmeel.prefix/lib/python3.X/site-packages/pinocchio/__init__.py
        roots.extend(Path(spec.origin).parents)
    for root in roots:
        for share in (root / "cmeel.prefix" / "share", root / "share"):
            if share not in candidates:
                candidates.append(share)
    return candidates


@functools.lru_cache(maxsize=None)
def urdf_path(relative: str) -> tuple[Path, Path]:
    """Locate a URDF of the installed example-robot-data package.

    Args:
        relative: the URDF's path under ``example-robot-data/robots/`` (an
            :attr:`ArmDescription.urdf`).

    Returns:
        ``(urdf, package_dir)``: the URDF file and the folder that resolves its
        ``package://example-robot-data/...`` mesh references.

    Raises:
        MissingExtraError: example-robot-data is not installed (the message says how to install it).
    """
    subdir = Path("example-robot-data", "robots", relative)
    for share in _cmeel_share_dirs():
        urdf = share / subdir
        if urdf.is_file():
            return urdf, share
    raise MissingExtraError(
        f"the URDF {subdir} was not found in any cmeel prefix; the package example-robot-data, which "
        f"cdsp's 'robots' extra installs, is not installed: {_INSTALL_HINT}",
        extra="robots",
        modules=("example-robot-data",),
    )


@functools.lru_cache(maxsize=None)
def full_model(relative: str) -> pin.Model:
    """The whole robot of a URDF (every joint), loaded once."""
    urdf, _ = urdf_path(relative)
    return pin.buildModelFromUrdf(str(urdf))


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion (w, x, y, z), w >= 0.

    Pinocchio's quaternions are (x, y, z, w); this is the one place robots/ converts them.
    """
    q = quat.from_xyzw(pin.Quaternion(rotation).coeffs())
    return -q if q[0] < 0 else q


class Arm:
    """One arm of an example-robot-data robot as a Pinocchio model of its joints, with its frame and limits.

    Args:
        description: an :class:`ArmDescription` or its name (``"panda"``, ``"ur5"``,
            ``"baxter_right"``, ...: :data:`robots.arms.ARM_DESCRIPTIONS`).
        frame: the controlled frame; default the description's (the end effector).
        velocity_limits: shape (n,) [rad/s]; default the URDF's.
        acceleration_limits: shape (n,) [rad/s^2]; default the description's.
        locked_posture: joint name -> value for locked joints (default: the description's,
            every other locked joint at 0 or its neutral value).

    Raises:
        ParameterError: an unknown arm or frame (the message lists the valid names), or
            limits of the wrong shape.
        ModelFileError: the installed URDF lacks a joint of the description.
        MissingExtraError: example-robot-data is not installed.
    """

    def __init__(
        self,
        description: ArmDescription | str,
        *,
        frame: str | None = None,
        velocity_limits: Sequence[float] | None = None,
        acceleration_limits: Sequence[float] | None = None,
        locked_posture: Mapping[str, float] | None = None,
    ) -> None:
        if isinstance(description, str):
            if description not in ARM_DESCRIPTIONS:
                raise ParameterError(f"unknown arm {description!r}; valid arms: {', '.join(ARM_DESCRIPTIONS)}")
            description = ARM_DESCRIPTIONS[description]
        self._description = description
        full = full_model(description.urdf)
        self._joint_names = tuple(description.joints)
        missing = [name for name in self._joint_names if not full.existJointName(name)]
        if missing:
            urdf = urdf_path(description.urdf)[0]  # the installed URDF is not the one this was written for
            raise ModelFileError(f"{urdf}: no joint {', '.join(missing)} (another example-robot-data version?)", path=urdf)
        q_full = pin.neutral(full)
        locked_values = dict(description.locked)
        if locked_posture is not None:
            locked_values.update(locked_posture)
        for name, value in locked_values.items():
            if not full.existJointName(name) or name in self._joint_names:
                raise ParameterError(f"cannot lock {name!r}: not a joint of {description.title} outside the arm")
            joint = full.joints[full.getJointId(name)]
            if joint.nq != 1 or not np.isfinite(value):
                raise ParameterError(f"cannot lock {name!r} at {value!r}: one finite value per one-coordinate joint")
            q_full[joint.idx_q] = value
        self._full_reference = q_full.copy()
        self._full_reference.setflags(write=False)
        locked = [full.getJointId(name) for name in full.names[1:] if name not in self._joint_names]
        self._model = pin.buildReducedModel(full, locked, q_full)
        self._data = self._model.createData()
        if tuple(self._model.names[1:]) != self._joint_names or self._model.nq != len(self._joint_names):
            urdf = urdf_path(description.urdf)[0]
            raise ModelFileError(f"{urdf}: expected the arm joints {self._joint_names} in this order, each with one "
                                 f"coordinate, got {tuple(self._model.names[1:])}", path=urdf)  # fmt: skip
        # Where each arm joint sits in the full configuration (for the viewer).
        self._full_index = np.array([full.joints[full.getJointId(n)].idx_q for n in self._joint_names])

        self._frame_name = description.frame if frame is None else frame
        self._frame_id = self._check_frame(self._frame_name)

        velocity = self._model.velocityLimit if velocity_limits is None else velocity_limits
        acceleration = description.acceleration if acceleration_limits is None else acceleration_limits
        self._limits = JointLimits(
            names=self._joint_names,
            lower=self._model.lowerPositionLimit,
            upper=self._model.upperPositionLimit,
            velocity=velocity,
            acceleration=acceleration,
        )
        self._neutral = np.array(description.neutral, dtype=np.float64)
        self._neutral.setflags(write=False)
        if self._limits.violations(self._neutral):
            raise ModelFileError(f"{description.name}: the neutral posture is outside the URDF's limits: "
                                 f"{'; '.join(self._limits.violations(self._neutral))}",
                                 path=urdf_path(description.urdf)[0])  # fmt: skip
        self._down: np.ndarray | None = None

    # --- names and limits ----------------------------------------------------------------
    def arm_frames(self) -> list[str]:
        """Names of the frames that move with this arm (the valid ``frame`` values)."""
        # Joint frames and body frames can share a name: keep each name once, in model order.
        return list(dict.fromkeys(f.name for f in self._model.frames if f.parentJoint > 0))

    def _check_frame(self, name: str) -> int:
        valid = self.arm_frames()
        if name not in valid:
            raise ParameterError(
                f"unknown frame {name!r} for {self._description.title}; end-effector frames: "
                f"{', '.join(self._description.frames)}; all {len(valid)} frames on this arm: {', '.join(valid)}"
            )
        return self._model.getFrameId(name)

    @property
    def description(self) -> ArmDescription:
        """What the arm was built from."""
        return self._description

    @property
    def name(self) -> str:
        """The arm's name (``baxter_right``, ``panda``, ``ur5``)."""
        return self._description.name

    @property
    def robot(self) -> str:
        """The robot (``--robot``): ``baxter``, ``panda``, ``ur5``."""
        return self._description.robot

    @property
    def title(self) -> str:
        """For messages: ``Baxter's right arm``, ``the Franka Panda``, ``the UR5``."""
        return self._description.title

    @property
    def frame_name(self) -> str:
        """The controlled frame."""
        return self._frame_name

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The joint names, in configuration order."""
        return self._joint_names

    @property
    def n_joints(self) -> int:
        """Number of controlled joints (the size of a configuration)."""
        return len(self._joint_names)

    @property
    def limits(self) -> JointLimits:
        """Position, velocity and acceleration limits of the joints."""
        return self._limits

    @property
    def neutral(self) -> np.ndarray:
        """The neutral posture, shape (n,) [rad] (read-only)."""
        return self._neutral

    @property
    def model(self) -> pin.Model:
        """The reduced Pinocchio model of the arm's joints (do not modify)."""
        return self._model

    @property
    def full_model(self) -> pin.Model:
        """The whole robot's Pinocchio model (do not modify)."""
        return full_model(self._description.urdf)

    @property
    def urdf(self) -> Path:
        """The URDF file."""
        return urdf_path(self._description.urdf)[0]

    @property
    def package_dir(self) -> Path:
        """The folder that resolves the URDF's ``package://`` mesh references."""
        return urdf_path(self._description.urdf)[1]

    def full_configuration(self, q: Any) -> np.ndarray:
        """The whole robot's configuration for an arm configuration (locked joints at their posture).

        Args:
            q: shape (n,) or (m, n) [rad].

        Returns:
            shape (nq,) or (m, nq) of :attr:`full_model`.
        """
        q = np.asarray(q, dtype=np.float64)
        out = np.broadcast_to(self._full_reference, q.shape[:-1] + (self._full_reference.size,)).copy()
        out[..., self._full_index] = q
        return out

    def check_configuration(self, q: Any, name: str = "q") -> np.ndarray:
        """Validate an arm configuration: shape (n,), finite, within the position limits.

        Returns:
            a float64 copy.

        Raises:
            ParameterError: with the offending joints named.
        """
        out = float_array(q, name)
        n = self.n_joints
        if out.shape != (n,) or not np.all(np.isfinite(out)):
            raise ParameterError(f"{name} must be a finite vector of {n} joint angles [rad], got shape {out.shape}")
        broken = self._limits.violations(out)
        if broken:
            raise ParameterError(f"{name} is outside the joint limits: {'; '.join(broken)}")
        return out

    # --- kinematics ----------------------------------------------------------------------
    def forward_kinematics(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """Pose of the controlled frame in the world (the robot's base) frame.

        Args:
            q: shape (n,) [rad].

        Returns:
            ``(position (3,) [m], quaternion (4,) (w, x, y, z))``.
        """
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q, dtype=np.float64))
        placement = self._data.oMf[self._frame_id]
        return placement.translation.copy(), quaternion_from_rotation(placement.rotation)

    def pose_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose and Jacobian of the controlled frame, in one kinematics pass (the control tick).

        Args:
            q: shape (n,) [rad], float64.

        Returns:
            ``(position (3,) [m], quaternion (4,) wxyz, jacobian (6, n))``; the Jacobian's rows are
            ``[v; omega]`` in the world frame at the frame's origin (``LOCAL_WORLD_ALIGNED``).
        """
        pin.computeJointJacobians(self._model, self._data, q)
        pin.updateFramePlacement(self._model, self._data, self._frame_id)
        jacobian = pin.getFrameJacobian(self._model, self._data, self._frame_id, pin.LOCAL_WORLD_ALIGNED)
        placement = self._data.oMf[self._frame_id]
        return placement.translation.copy(), quaternion_from_rotation(placement.rotation), jacobian

    # --- the demos' task workspace -------------------------------------------------------
    @property
    def down_quaternion(self) -> np.ndarray:
        """The controlled frame's orientation at the neutral posture, turned (least rotation) so its z axis points down."""
        if self._down is None:
            _, q0 = self.forward_kinematics(self._neutral)
            z = quat.to_matrix(q0)[:, 2]
            down = np.array([0.0, 0.0, -1.0])
            axis = np.cross(z, down)
            angle = np.arctan2(np.linalg.norm(axis), z @ down)
            turn = quat.from_rotation_vector(axis / np.linalg.norm(axis) * angle) if angle > 1e-12 else quat.IDENTITY
            self._down = quat.multiply(turn, q0)
            self._down.setflags(write=False)
        return self._down

    def task_pose(self, position: Any, quaternion: Any | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Poses of the demos' reference tasks (:data:`robots.arms.REFERENCE_ORIGIN`) in this arm's workspace.

        ``p' = origin + scale (p - REFERENCE_ORIGIN)`` with the description's
        :class:`~robots.arms.TaskWorkspace`; ``q' = q conj(REFERENCE_DOWN) down``: the same
        world-frame turn from "tool pointing down", applied to this arm's own down-pointing tool
        (:attr:`down_quaternion`). The identity for Baxter's right arm.

        Args:
            position: shape (..., 3) [m].
            quaternion: shape (..., 4) wxyz, or None.

        Returns:
            ``(positions, quaternions)`` of the same shapes (None when ``quaternion`` is None).
        """
        workspace = self._description.workspace
        position = np.asarray(workspace.origin) + workspace.scale * (float_array(position, "position") - np.asarray(REFERENCE_ORIGIN))
        if quaternion is None:
            return position, None
        return position, quat.multiply(quaternion, self.tool_change)

    @property
    def tool_change(self) -> np.ndarray:
        """``conj(REFERENCE_DOWN) down``: the body-frame turn from the reference tool to this arm's (identity when they agree to 1e-6)."""
        change = quat.multiply(quat.conjugate(np.asarray(REFERENCE_DOWN)), self.down_quaternion)
        change = change if change[0] >= 0 else -change
        return quat.IDENTITY.copy() if quat.distance(change, quat.IDENTITY) < 1e-6 else change / np.linalg.norm(change)

    def __repr__(self) -> str:
        return f"Arm({self.name!r}, frame={self._frame_name!r})"


def load_arm(robot: str = "baxter", side: str | None = None, **options: Any) -> Arm:
    """The arm of ``robot`` (``--robot``: :data:`robots.arms.ROBOT_NAMES`), ``side`` for a two-armed robot.

    Baxter's arms are :class:`robots.baxter.BaxterArm` objects (an :class:`Arm`); ``options``
    go to the constructor.

    Raises:
        ParameterError: an unknown robot or arm, listing the choices.
    """
    description = description_of(robot, side)
    if description.robot == "baxter":
        from robots.baxter import BaxterArm

        return BaxterArm(description.side, **options)
    return Arm(description, **options)
