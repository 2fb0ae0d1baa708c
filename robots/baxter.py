"""The Baxter model: one arm of the URDF shipped by example-robot-data, loaded by Pinocchio.

The PyPI package ``example-robot-data`` (6.0.0) ships the URDF and meshes under the cmeel
prefix's ``share/`` folder and has no Python loader; :func:`baxter_urdf_path` finds them
there (no download). The URDF has 19 joints: ``head_pan``, 7 per arm (``s0 s1 e0 e1 w0 w1
w2``) and 2 gripper fingers per arm. A :class:`BaxterArm` keeps the 7 joints of one arm and
locks every other joint (head, fingers, the other arm) at a fixed posture, so its
configuration is a vector of 7 joint angles [rad].

Limits: position and velocity limits come from the URDF for the arm joints. ``head_pan``'s
URDF limits are nonsense (velocity 10000 rad/s); it is locked at 0 here. The URDF has no
acceleration limits: :data:`DEFAULT_ACCELERATION_LIMITS` are chosen defaults (see there),
overridable per arm.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from cdsp.exceptions import MissingExtraError, ModelFileError, ParameterError
from cdsp.spaces import quaternion as quat
from robots._values import float_array

#: The arms of Baxter.
ARMS = ("left", "right")

#: Joint name suffixes of one arm, from the shoulder to the wrist (``right_s0``, ...).
ARM_JOINTS = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")

#: Baxter's "untucked" posture (Rethink's ``tuck_arms.py -u``), the default neutral posture
#: and the default null-space posture of the IK [rad], in :data:`ARM_JOINTS` order.
UNTUCKED = {
    "left": (-0.08, -1.0, -1.19, 1.94, 0.67, 1.03, -0.50),
    "right": (0.08, -1.0, 1.19, 1.94, -0.67, 1.03, 0.50),
}

#: Acceleration limits [rad/s^2] used when none are given. The URDF has none; these are
#: chosen: about 2.7x the velocity limit per second, so that each joint reaches its
#: velocity limit in roughly 0.4 s (shoulder and elbow: 1.5 rad/s -> 4 rad/s^2; wrist:
#: 4 rad/s -> 8 rad/s^2), which is gentle for a series-elastic arm.
DEFAULT_ACCELERATION_LIMITS = (4.0, 4.0, 4.0, 4.0, 8.0, 8.0, 8.0)

#: The end-effector frames a user usually wants, per arm (``{arm}`` is replaced).
GRIPPER_FRAMES = ("{arm}_gripper", "{arm}_endpoint", "{arm}_hand")

_ERD_SUBDIR = Path("example-robot-data", "robots", "baxter_description", "urdf", "baxter.urdf")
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


@functools.lru_cache(maxsize=1)
def baxter_urdf_path() -> tuple[Path, Path]:
    """Locate Baxter's URDF in the installed example-robot-data package.

    Returns:
        ``(urdf, package_dir)``: the URDF file and the folder that resolves its
        ``package://example-robot-data/...`` mesh references.

    Raises:
        MissingExtraError: example-robot-data is not installed (the message says how to install it).
    """
    for share in _cmeel_share_dirs():
        urdf = share / _ERD_SUBDIR
        if urdf.is_file():
            return urdf, share
    raise MissingExtraError(
        f"Baxter's URDF ({_ERD_SUBDIR}) was not found in any cmeel prefix; the package "
        f"example-robot-data, which cdsp's 'robots' extra installs, is not installed: {_INSTALL_HINT}",
        extra="robots",
        modules=("example-robot-data",),
    )


@functools.lru_cache(maxsize=1)
def _full_model() -> pin.Model:
    urdf, _ = baxter_urdf_path()
    return pin.buildModelFromUrdf(str(urdf))


@dataclasses.dataclass(frozen=True, eq=False)
class JointLimits:
    """Limits of the 7 joints of one arm, in :data:`ARM_JOINTS` order.

    Attributes:
        names: joint names, e.g. ``("right_s0", ...)``.
        lower: shape (7,) [rad].
        upper: shape (7,) [rad].
        velocity: shape (7,) [rad/s], symmetric (``|qdot| <= velocity``).
        acceleration: shape (7,) [rad/s^2], symmetric.
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self) -> None:
        for field in ("lower", "upper", "velocity", "acceleration"):
            value = np.array(getattr(self, field), dtype=np.float64)
            if value.shape != (len(self.names),) or not np.all(np.isfinite(value)):
                raise ParameterError(
                    f"joint limit {field!r} must be a finite vector of shape ({len(self.names)},), got {value.shape}"
                )
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        if np.any(self.lower >= self.upper):
            raise ParameterError("every lower position limit must be below the upper one")
        for field in ("velocity", "acceleration"):
            if np.any(getattr(self, field) <= 0):
                raise ParameterError(f"{field} limits must be positive, got {getattr(self, field)}")

    def violations(self, q: Any, qdot: Any | None = None, *, atol: float = 1e-9) -> list[str]:
        """Describe every limit that ``q`` (and ``qdot``) break; empty when all hold.

        Args:
            q: shape (7,) or (n, 7) [rad].
            qdot: same shape [rad/s], optional.
            atol: tolerance [rad, rad/s].
        """
        out = []
        q = np.atleast_2d(q)
        for j, name in enumerate(self.names):
            low, high = q[:, j].min(), q[:, j].max()
            if low < self.lower[j] - atol or high > self.upper[j] + atol:
                out.append(f"{name} position in [{low:.4f}, {high:.4f}], limits [{self.lower[j]:.4f}, {self.upper[j]:.4f}] rad")
        if qdot is not None:
            speed = np.abs(np.atleast_2d(qdot)).max(axis=0)
            for j, name in enumerate(self.names):
                if speed[j] > self.velocity[j] + atol:
                    out.append(f"{name} speed {speed[j]:.4f} > limit {self.velocity[j]:.4f} rad/s")
        return out


def _check_arm(arm: str) -> str:
    if arm not in ARMS:
        raise ParameterError(f"unknown arm {arm!r}; valid arms: {', '.join(ARMS)}")
    return arm


class BaxterArm:
    """One arm of Baxter as a 7-joint Pinocchio model, with its gripper frame and limits.

    Every joint not on the arm is locked: ``head_pan`` at 0, the fingers at 0 (closed), the
    other arm at ``other_arm_posture`` (default: untucked).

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
        other = "left" if arm == "right" else "right"
        full = _full_model()
        self._joint_names = tuple(f"{arm}_{j}" for j in ARM_JOINTS)
        locked_posture = np.asarray(UNTUCKED[other] if other_arm_posture is None else other_arm_posture, dtype=np.float64)
        if locked_posture.shape != (7,) or not np.all(np.isfinite(locked_posture)):
            raise ParameterError(f"other_arm_posture must be a finite vector of shape (7,), got {locked_posture.shape}")
        q_full = pin.neutral(full)
        for name, value in zip((f"{other}_{j}" for j in ARM_JOINTS), locked_posture):
            q_full[full.joints[full.getJointId(name)].idx_q] = value
        self._full_reference = q_full.copy()
        self._full_reference.setflags(write=False)
        locked = [full.getJointId(name) for name in full.names[1:] if name not in self._joint_names]
        self._model = pin.buildReducedModel(full, locked, q_full)
        self._data = self._model.createData()
        # Where each arm joint sits in the full 19-joint configuration (for the viewer).
        self._full_index = np.array([full.joints[full.getJointId(n)].idx_q for n in self._joint_names])
        if tuple(self._model.names[1:]) != self._joint_names:
            urdf = baxter_urdf_path()[0]  # the installed URDF is not the one this code was written for
            raise ModelFileError(f"{urdf}: expected the arm joints {self._joint_names}, got {tuple(self._model.names[1:])} "
                                 "(another example-robot-data version?)", path=urdf)  # fmt: skip

        self._frame_name = f"{arm}_gripper" if frame is None else frame
        self._frame_id = self._check_frame(self._frame_name)

        velocity = self._model.velocityLimit if velocity_limits is None else velocity_limits
        acceleration = DEFAULT_ACCELERATION_LIMITS if acceleration_limits is None else acceleration_limits
        self._limits = JointLimits(
            names=self._joint_names,
            lower=self._model.lowerPositionLimit,
            upper=self._model.upperPositionLimit,
            velocity=velocity,
            acceleration=acceleration,
        )
        self._neutral = np.array(UNTUCKED[arm], dtype=np.float64)
        self._neutral.setflags(write=False)

    # --- names and limits ----------------------------------------------------------------
    def arm_frames(self) -> list[str]:
        """Names of the frames that move with this arm (the valid ``frame`` values)."""
        # Joint frames and body frames can share a name: keep each name once, in model order.
        return list(dict.fromkeys(f.name for f in self._model.frames if f.parentJoint > 0))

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

    @property
    def frame_name(self) -> str:
        """The controlled frame."""
        return self._frame_name

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The 7 joint names, in configuration order."""
        return self._joint_names

    @property
    def limits(self) -> JointLimits:
        """Position, velocity and acceleration limits of the 7 joints."""
        return self._limits

    @property
    def neutral(self) -> np.ndarray:
        """The untucked posture, shape (7,) [rad] (read-only)."""
        return self._neutral

    @property
    def model(self) -> pin.Model:
        """The reduced 7-joint Pinocchio model (do not modify)."""
        return self._model

    @property
    def full_model(self) -> pin.Model:
        """The full 19-joint Pinocchio model (do not modify)."""
        return _full_model()

    def full_configuration(self, q: Any) -> np.ndarray:
        """The 19-joint configuration for an arm configuration (locked joints at their posture).

        Args:
            q: shape (7,) or (n, 7) [rad].

        Returns:
            shape (19,) or (n, 19).
        """
        q = np.asarray(q, dtype=np.float64)
        out = np.broadcast_to(self._full_reference, q.shape[:-1] + (self._full_reference.size,)).copy()
        out[..., self._full_index] = q
        return out

    def check_configuration(self, q: Any, name: str = "q") -> np.ndarray:
        """Validate an arm configuration: shape (7,), finite, within the position limits.

        Returns:
            a float64 copy.

        Raises:
            ParameterError: with the offending joints named.
        """
        out = float_array(q, name)
        if out.shape != (7,) or not np.all(np.isfinite(out)):
            raise ParameterError(f"{name} must be a finite vector of 7 joint angles [rad], got shape {out.shape}")
        broken = self._limits.violations(out)
        if broken:
            raise ParameterError(f"{name} is outside the joint limits: {'; '.join(broken)}")
        return out

    # --- kinematics ----------------------------------------------------------------------
    def forward_kinematics(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """Pose of the controlled frame in the world (Baxter's base) frame.

        Args:
            q: shape (7,) [rad].

        Returns:
            ``(position (3,) [m], quaternion (4,) (w, x, y, z))``.
        """
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q, dtype=np.float64))
        placement = self._data.oMf[self._frame_id]
        return placement.translation.copy(), quaternion_from_rotation(placement.rotation)

    def pose_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose and Jacobian of the controlled frame, in one kinematics pass (the control tick).

        Args:
            q: shape (7,) [rad], float64.

        Returns:
            ``(position (3,) [m], quaternion (4,) wxyz, jacobian (6, 7))``; the Jacobian's rows are
            ``[v; omega]`` in the world frame at the frame's origin (``LOCAL_WORLD_ALIGNED``).
        """
        pin.computeJointJacobians(self._model, self._data, q)
        pin.updateFramePlacement(self._model, self._data, self._frame_id)
        jacobian = pin.getFrameJacobian(self._model, self._data, self._frame_id, pin.LOCAL_WORLD_ALIGNED)
        placement = self._data.oMf[self._frame_id]
        return placement.translation.copy(), quaternion_from_rotation(placement.rotation), jacobian

    def __repr__(self) -> str:
        return f"BaxterArm(arm={self._arm!r}, frame={self._frame_name!r})"


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion (w, x, y, z), w >= 0.

    Pinocchio's quaternions are (x, y, z, w); this is the one place robots/ converts them.
    """
    q = quat.from_xyzw(pin.Quaternion(rotation).coeffs())
    return -q if q[0] < 0 else q

