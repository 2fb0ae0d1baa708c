"""cdsp: contracting dynamical-system movement primitives learned with CasADi/IPOPT."""

import importlib as _importlib
from typing import TYPE_CHECKING as _TYPE_CHECKING

# Names -> defining module, imported on first use (``cdsp.fit`` loads the learner then), so that
# ``import cdsp.cli`` (the command line's parser, ``cdsp --help``) loads neither CasADi nor SciPy.
_EXPORTS = {
    "Box": "cdsp.certificates.region",
    "Demonstration": "cdsp.data.demonstration", "check_common_goal": "cdsp.data.demonstration",
    "PoseDemonstration": "cdsp.data.pose_demonstration",
    **{name: "cdsp.exceptions" for name in (
        "CdspError", "CertificateError", "CompilerError", "DemonstrationError", "ExportError", "FitError",
        "MetricInputError", "ModelFileError", "ParameterError", "QuaternionError", "RecordingError", "RegionWarning",
        "SolverError")},
    "export_c": "cdsp.export.exporter",
    "load": "cdsp.io", "save": "cdsp.io",
    "fit": "cdsp.learn",
    "fit_orientation": "cdsp.learn.orientation",
    "fit_pose": "cdsp.learn.pose",
    "OrientationPrimitive": "cdsp.primitives.orientation", "hold_orientation": "cdsp.primitives.orientation",
    "PosePrimitive": "cdsp.primitives.pose",
    "PositionPrimitive": "cdsp.primitives.position", "Rollout": "cdsp.primitives.position",
    "StateDependentPrimitive": "cdsp.primitives.state_dependent",
}  # fmt: skip

if _TYPE_CHECKING:  # what static tools (type checkers, the API reference) read
    from cdsp.certificates.region import Box
    from cdsp.data.demonstration import Demonstration, check_common_goal
    from cdsp.data.pose_demonstration import PoseDemonstration
    from cdsp.exceptions import (
        CdspError,
        CertificateError,
        CompilerError,
        DemonstrationError,
        ExportError,
        FitError,
        MetricInputError,
        ModelFileError,
        ParameterError,
        QuaternionError,
        RecordingError,
        RegionWarning,
        SolverError,
    )
    from cdsp.export.exporter import export_c
    from cdsp.io import load, save
    from cdsp.learn import fit
    from cdsp.learn.orientation import fit_orientation
    from cdsp.learn.pose import fit_pose
    from cdsp.primitives.orientation import OrientationPrimitive, hold_orientation
    from cdsp.primitives.pose import PosePrimitive
    from cdsp.primitives.position import PositionPrimitive, Rollout
    from cdsp.primitives.state_dependent import StateDependentPrimitive



__all__ = [
    "Box",
    "CdspError",
    "CertificateError",
    "CompilerError",
    "Demonstration",
    "DemonstrationError",
    "ExportError",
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
    "export_c",
    "fit",
    "fit_orientation",
    "fit_pose",
    "hold_orientation",
    "load",
    "save",
]


def _installed_version() -> str:
    import importlib.metadata as _metadata

    try:
        return _metadata.version("cdsp")
    except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str) -> object:
    if name == "__version__":  # read from the package metadata on first use (importlib.metadata is slow to load)
        value = globals()["__version__"] = _installed_version()
        return value
    if name in _EXPORTS:
        value = getattr(_importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cdsp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
