"""cdsp: contracting dynamical-system movement primitives learned with CasADi/IPOPT."""

import importlib.metadata as _metadata

from cdsp.certificates.region import Box
from cdsp.data.demonstration import Demonstration, check_common_goal
from cdsp.data.pose_demonstration import PoseDemonstration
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
from cdsp.learn.orientation import fit_orientation
from cdsp.learn.pose import fit_pose
from cdsp.primitives.orientation import OrientationPrimitive, hold_orientation
from cdsp.primitives.pose import PosePrimitive
from cdsp.primitives.position import PositionPrimitive, Rollout
from cdsp.primitives.state_dependent import StateDependentPrimitive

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
