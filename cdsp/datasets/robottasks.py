"""The "robottasks" recorded end-effector poses (Auddy et al.), read from a folder of .npy files.

Each file holds a float64 array (9, 1000, 7): demonstrations x samples x (px, py, pz, qw, qx,
qy, qz), positions in centimetres, unit quaternions scalar first. No timestamps are stored;
the benchmark protocol (``shared/ANCHORS.md``) puts every demonstration on a uniform 10 s
clock. The files are not shipped with cdsp: pass the folder that holds them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import DemonstrationError

ROBOTTASKS = ("openbox", "pouring", "bottle2shelf")

#: Duration given to every demonstration [s].
DURATION = 10.0


def load_robottasks(folder: str | os.PathLike, task: str, duration: float = DURATION) -> list[PoseDemonstration]:
    """The demonstrations of one task, on a uniform clock of ``duration`` seconds.

    Raises:
        DemonstrationError: unknown task, missing file, or an array of another layout.
    """
    if task not in ROBOTTASKS:
        raise DemonstrationError(f"unknown robottasks task {task!r}; expected one of {', '.join(ROBOTTASKS)}")
    path = Path(folder) / f"{task}.npy"
    if not path.is_file():
        raise DemonstrationError(f"{path}: no such file (expected the robottasks folder holding {task}.npy)")
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DemonstrationError(f"{path}: cannot read: {exc}") from exc
    if data.ndim != 3 or data.shape[2] != 7:
        raise DemonstrationError(f"{path}: expected an array (demonstrations, samples, 7), got {data.shape}")
    t = np.linspace(0.0, duration, data.shape[1])
    return [
        PoseDemonstration(t, demo[:, :3], demo[:, 3:], label=f"{task}[{i}]") for i, demo in enumerate(data)
    ]
