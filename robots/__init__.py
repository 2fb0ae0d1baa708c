"""robots: play cdsp movement primitives on Baxter, a Franka Panda or a UR5 (Pinocchio kinematics, IK, toppra, meshcat).

``cdsp`` never imports this package (its CLI's ``demo`` and ``play`` commands aside); its
packages are cdsp's ``robots`` extra (``pip install 'cdsp[robots]'``). The pieces:

- :mod:`robots.arms`: the arms (:class:`ArmDescription`: URDF of example-robot-data, joints,
  end-effector frame, neutral posture, acceleration limits with their source, task workspace)
  and the ``--robot`` names.
- :mod:`robots.arm`: :class:`Arm`, one arm as a Pinocchio model with its frame and limits
  (:func:`load_arm` by ``--robot`` name); :mod:`robots.baxter`: :class:`BaxterArm`, one of
  Baxter's arms; :mod:`robots.limits`: :class:`JointLimits`.
- :mod:`robots.fields`: the task-space velocity field protocol the controller plays
  (cdsp's ``PosePrimitive`` is one), adapters for position-only primitives, and
  :func:`tick_stepper`: the primitive's rollout step the control tick runs (its time law).
- :mod:`robots.ik`: the differential-IK step (a small QP within the joint limits).
- :mod:`robots.placement`: recordings and models put into an arm's workspace (units, turn,
  scale, position; ``--place``), checked reachable with margin, with a report.
- :mod:`robots.playback`: the closed-loop control at 100 Hz, pushes and goal changes.
- :mod:`robots.retiming`: toppra time-parameterisation of a joint path (a pushed run piece by piece).
- :mod:`robots.trajectories`: the runs' joint trajectories as CSV or npz (``--save-trajectory``).
- :mod:`robots.viewer`: meshcat scenes, saved as standalone HTML (imported on demand: it
  pulls in meshcat); :mod:`robots.demo_scene`: what a demo's scene shows (the task's props,
  :mod:`robots.scene_props`; the page text, :mod:`robots.scene_page`; meshes decimated part by
  part, :mod:`robots.mesh_decimation`); :mod:`robots.live_view`: ``--live``, the runs streamed
  to a meshcat server on 127.0.0.1 while they are simulated.
- :mod:`robots.demos`: the demos behind ``cdsp demo ...``.
"""

import importlib
from typing import Any

from cdsp._extras import require_extra

# Pinocchio, meshcat, toppra and the IK solvers come with cdsp's robots extra. Checked here,
# without importing them, so that any way into the package says what to install.
require_extra("robots", "the robots package (robot playback: cdsp demo, cdsp play)")

# Names -> defining module. Imported on first use, so that ``import robots.cli`` (which the
# ``cdsp`` command line does to build its parser) does not load Pinocchio and meshcat.
_EXPORTS = {
    "ARMS": "robots.baxter", "BaxterArm": "robots.baxter", "JointLimits": "robots.limits",
    "Arm": "robots.arm", "load_arm": "robots.arm", "ArmDescription": "robots.arms",
    "ARM_DESCRIPTIONS": "robots.arms", "ROBOT_NAMES": "robots.arms", "TaskWorkspace": "robots.arms",
    "HeldOrientation": "robots.fields", "PlanarField": "robots.fields", "PointAttractor": "robots.fields",
    "PositionField": "robots.fields", "TaskSpaceField": "robots.fields", "TickStepper": "robots.fields",
    "tick_stepper": "robots.fields",
    "DifferentialIK": "robots.ik", "IkProblem": "robots.ik", "IkStep": "robots.ik",
    "GoalChange": "robots.playback", "PlaybackReport": "robots.playback", "Push": "robots.playback",
    "play": "robots.playback", "reach": "robots.playback",
    "Placement": "robots.placement", "PlacementReport": "robots.placement", "place": "robots.placement",
    "RetimedPath": "robots.retiming", "retime": "robots.retiming", "retime_run": "robots.retiming",
    "JointTrajectory": "robots.trajectories", "read_trajectories": "robots.trajectories",
    "write_trajectories": "robots.trajectories",
}  # fmt: skip


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'robots' has no attribute {name!r}")


__all__ = [
    "ARMS",
    "ARM_DESCRIPTIONS",
    "ROBOT_NAMES",
    "Arm",
    "ArmDescription",
    "BaxterArm",
    "DifferentialIK",
    "GoalChange",
    "HeldOrientation",
    "IkProblem",
    "IkStep",
    "JointLimits",
    "JointTrajectory",
    "Placement",
    "PlacementReport",
    "PlanarField",
    "PlaybackReport",
    "PointAttractor",
    "PositionField",
    "Push",
    "RetimedPath",
    "TaskSpaceField",
    "TaskWorkspace",
    "TickStepper",
    "load_arm",
    "place",
    "play",
    "reach",
    "read_trajectories",
    "retime",
    "retime_run",
    "tick_stepper",
    "write_trajectories",
]
