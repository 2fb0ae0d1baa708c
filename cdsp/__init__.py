"""cdsp: contracting dynamical-system movement primitives learned with CasADi/IPOPT."""

import importlib.metadata as _metadata

from cdsp.demonstration import Demonstration, check_common_goal
from cdsp.ds import PositionPrimitive, Rollout
from cdsp.exceptions import (
    CdspError,
    CertificateError,
    DemonstrationError,
    FitError,
    MetricInputError,
    ModelFileError,
    ParameterError,
    QuaternionError,
    RecordingError,
    RegionWarning,
    SolverError,
)
from cdsp.io import load, save
from cdsp.learn import fit
from cdsp.orientation import OrientationPrimitive, fit_orientation, hold_orientation
from cdsp.pose import PosePrimitive, fit_pose
from cdsp.pose_demonstration import PoseDemonstration
from cdsp.region import Box
from cdsp.state_dependent_ds import StateDependentPrimitive

try:
    __version__ = _metadata.version("cdsp")
except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "Box",
    "CdspError",
    "CertificateError",
    "Demonstration",
    "DemonstrationError",
    "FitError",
    "MetricInputError",
    "ModelFileError",
    "ParameterError",
    "OrientationPrimitive",
    "PoseDemonstration",
    "PosePrimitive",
    "PositionPrimitive",
    "QuaternionError",
    "RecordingError",
    "RegionWarning",
    "Rollout",
    "SolverError",
    "StateDependentPrimitive",
    "check_common_goal",
    "fit",
    "fit_orientation",
    "fit_pose",
    "hold_orientation",
    "load",
    "save",
]
