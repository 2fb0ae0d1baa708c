"""The "robottasks" recorded end-effector poses (Auddy et al.), read from a folder of .npy files.

The format: one file ``<task>.npy`` per task, a float array (demonstrations, samples, 7):
demonstrations x samples x (px, py, pz, qw, qx, qy, qz), positions in centimetres, unit
quaternions scalar first. No timestamps are stored; the benchmark protocol
(``docs/benchmarks.md``) puts every demonstration on a uniform 10 s clock. The public set has
three tasks (:data:`ROBOTTASKS`, each 9 demonstrations x 1000 samples); any other recording
in this format, under any file name, is read the same way (:func:`find_robottasks` lists a
folder's). The files are not shipped with cdsp: pass the folder that holds them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import DemonstrationError

#: The tasks of the public set, in the order the benchmark lists them.
ROBOTTASKS = ("openbox", "pouring", "bottle2shelf")

#: Duration given to every demonstration [s].
DURATION = 10.0

#: Columns of the last axis of a recording.
COLUMNS = ("px", "py", "pz", "qw", "qx", "qy", "qz")

_FORMAT = "an array (demonstrations, samples, 7) of px,py,pz [cm], qw,qx,qy,qz"  # what the messages say


def find_robottasks(folder: str | os.PathLike) -> list[str]:
    """The tasks of the recordings in ``folder`` (every ``<task>.npy``), the public set's first.

    Raises:
        DemonstrationError: ``folder`` is not a folder, or holds no .npy file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DemonstrationError(f"{folder}: no such folder (expected the folder holding the robottasks .npy files)")
    found = sorted(path.stem for path in folder.glob("*.npy") if path.is_file())
    if not found:
        raise DemonstrationError(f"{folder}: no recordings (<task>.npy files, each {_FORMAT}) in this folder")
    return [task for task in ROBOTTASKS if task in found] + [task for task in found if task not in ROBOTTASKS]


def load_robottasks(folder: str | os.PathLike, task: str, duration: float = DURATION) -> list[PoseDemonstration]:
    """The demonstrations of one task (the file ``folder/<task>.npy``), on a uniform clock of ``duration`` seconds.

    Raises:
        DemonstrationError: a task name that is not a file name, a missing, empty or unreadable
            file, an array of another layout, or values that are not finite or not poses.
    """
    if not task or Path(task).name != task or task in (".", ".."):
        raise DemonstrationError(f"robottasks task {task!r}: expected the name of a <task>.npy file in the folder")
    path = Path(folder) / f"{task}.npy"
    if not path.is_file():
        raise DemonstrationError(f"{path}: no such file (expected the robottasks folder holding {task}.npy)")
    if path.stat().st_size == 0:
        raise DemonstrationError(f"{path}: the file is empty (expected {_FORMAT})")
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DemonstrationError(f"{path}: cannot read: {exc} (expected a .npy file holding {_FORMAT})") from exc
    if not isinstance(data, np.ndarray) or data.ndim != 3 or data.shape[2] != 7:
        shape = getattr(data, "shape", type(data).__name__)
        raise DemonstrationError(f"{path}: expected {_FORMAT}, got an array of shape {shape}")
    if not np.issubdtype(data.dtype, np.number) or np.issubdtype(data.dtype, np.complexfloating):
        raise DemonstrationError(f"{path}: expected real numbers, got an array of {data.dtype}")
    if data.shape[0] == 0 or data.shape[1] < 2:
        raise DemonstrationError(f"{path}: expected at least one demonstration of at least 2 samples, got {data.shape}")
    data = data.astype(float, copy=False)
    if not np.all(np.isfinite(data)):
        demo, sample, _ = np.argwhere(~np.isfinite(data))[0]
        raise DemonstrationError(f"{path}: demonstration {demo}, sample {sample} is not finite (NaN or infinite)")
    t = np.linspace(0.0, duration, data.shape[1])
    demos = []
    for i, demo in enumerate(data):
        try:
            demos.append(PoseDemonstration(t, demo[:, :3], demo[:, 3:], label=f"{task}[{i}]"))
        except DemonstrationError as exc:  # e.g. quaternions that are not unit: say which file
            raise DemonstrationError(f"{path}: {exc}") from exc
    return demos
