"""Joint trajectories of playbacks written to a file (``--save-trajectory FILE`` of ``cdsp play`` and ``cdsp demo``).

For each run (``playback``, ``push``, ``goal_change``) two trajectories, each of times ``t``
[s], joint angles ``q`` [rad] and joint velocities ``qdot`` [rad/s], columns in the arm's
joint order (:attr:`robots.limits.JointLimits.names`):

- ``closed_loop``: the control ticks as played (:class:`robots.playback.PlaybackReport`: the
  joint angles at the start of each tick and the velocities commanded then). At a push the
  angles jump (the push is an external displacement, not a commanded motion).
- ``retimed``: toppra's time-optimal parameterisation of the same joint path under the
  velocity and acceleration limits (:func:`robots.retiming.retime_run`), from rest to rest; a
  pushed run is retimed before and after its push, the two pieces one after the other.

Two formats, chosen by the file's suffix:

- ``.csv``: one file, one row per sample, columns ``run, trajectory, t, q_<joint>...,
  qdot_<joint>...`` (``trajectory`` is ``closed_loop`` or ``retimed``), floats written with 17
  significant digits (they read back exactly);
- ``.npz``: NumPy arrays ``<run>/<trajectory>/t`` (n,), ``.../q`` and ``.../qdot`` (n, d) for d
  joints, plus ``runs``, ``joint_names``, ``arm`` (:attr:`robots.arm.Arm.name`: ``baxter_right``,
  ``panda``, ``ur5``, ...) and ``frame``.

The file is written atomically (a temporary file beside it, then :func:`os.replace`:
:func:`cdsp.io.replacing`); :func:`read_trajectories` reads either format back.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.io import replacing

#: The file suffixes ``--save-trajectory`` accepts.
SUFFIXES = (".csv", ".npz")
#: The two trajectories of each run.
KINDS = ("closed_loop", "retimed")


@dataclasses.dataclass(frozen=True, eq=False)
class JointTrajectory:
    """Samples of a joint trajectory: ``t`` (n,) [s], ``q`` (n, d) [rad], ``qdot`` (n, d) [rad/s]."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray


def trajectory_suffix(path: str | Path) -> str:
    """The format of a trajectory file from its suffix (``.csv`` or ``.npz``, any case).

    Raises:
        ParameterError: another suffix (the message lists the two).
    """
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ParameterError(f"a trajectory file must end in .csv or .npz (the format), got {str(path)!r}")
    return suffix


def run_trajectories(report: Any, retimed: Any) -> dict[str, JointTrajectory]:
    """``{"closed_loop": ..., "retimed": ...}`` of one run (a PlaybackReport and its RetimedPath)."""
    return {
        "closed_loop": JointTrajectory(np.asarray(report.t), np.asarray(report.q), np.asarray(report.qdot)),
        "retimed": JointTrajectory(np.asarray(retimed.t), np.asarray(retimed.q), np.asarray(retimed.qdot)),
    }


def write_trajectories(path: str | Path, runs: Mapping[str, Mapping[str, JointTrajectory]], joint_names: Any, *,
                       arm: str = "", frame: str = "") -> Path:  # fmt: skip
    """Write ``{run: {"closed_loop": JointTrajectory, "retimed": JointTrajectory}}`` to ``path`` (see the module docstring).

    Raises:
        ParameterError: a bad suffix, or trajectories whose widths differ from ``joint_names``.
        OSError: the file cannot be written (an existing file is then left as it was).
    """
    path = Path(path)
    suffix = trajectory_suffix(path)
    names = [str(name) for name in joint_names]
    for run, kinds in runs.items():
        for kind, trajectory in kinds.items():
            if kind not in KINDS or np.shape(trajectory.q) != (len(trajectory.t), len(names)) or \
                    np.shape(trajectory.qdot) != np.shape(trajectory.q):  # fmt: skip
                raise ParameterError(f"run {run!r}, {kind}: expected t (n,), q and qdot (n, {len(names)}), got "
                                     f"{np.shape(trajectory.t)}, {np.shape(trajectory.q)}, {np.shape(trajectory.qdot)}")
    with replacing(path, suffix=suffix) as tmp:
        if suffix == ".npz":
            arrays: dict[str, np.ndarray] = {"runs": np.array(list(runs), dtype=str), "joint_names": np.array(names, dtype=str),
                                             "arm": np.array(arm), "frame": np.array(frame)}  # fmt: skip
            for run, kinds in runs.items():
                for kind, trajectory in kinds.items():
                    for field in ("t", "q", "qdot"):
                        arrays[f"{run}/{kind}/{field}"] = np.asarray(getattr(trajectory, field), dtype=np.float64)
            with open(tmp, "wb") as handle:
                np.savez(handle, **arrays)
        else:
            with open(tmp, "w", newline="", encoding="utf-8") as handle:
                writer = csv.writer(handle)
                writer.writerow(["run", "trajectory", "t", *(f"q_{n}" for n in names), *(f"qdot_{n}" for n in names)])
                for run, kinds in runs.items():
                    for kind, trajectory in kinds.items():
                        for t, q, qdot in zip(trajectory.t, trajectory.q, trajectory.qdot, strict=True):
                            writer.writerow([run, kind, *(format(float(v), ".17g") for v in (t, *q, *qdot))])
    return path


def read_trajectories(path: str | Path) -> tuple[dict[str, dict[str, JointTrajectory]], list[str]]:
    """Read a file :func:`write_trajectories` wrote: ``({run: {kind: JointTrajectory}}, joint_names)``.

    Raises:
        ParameterError: a bad suffix, or a file that is not such a trajectory file.
    """
    path = Path(path)
    runs: dict[str, dict[str, JointTrajectory]] = {}
    if trajectory_suffix(path) == ".npz":
        with np.load(path, allow_pickle=False) as data:
            names = [str(n) for n in data["joint_names"]]
            for run in (str(r) for r in data["runs"]):
                runs[run] = {kind: JointTrajectory(*(data[f"{run}/{kind}/{field}"] for field in ("t", "q", "qdot")))
                             for kind in KINDS if f"{run}/{kind}/t" in data.files}  # fmt: skip
        return runs, names
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    header = rows[0] if rows else []
    if header[:3] != ["run", "trajectory", "t"] or (len(header) - 3) % 2:
        raise ParameterError(f"{path}: not a trajectory file (expected the columns run, trajectory, t, q_..., qdot_...)")
    d = (len(header) - 3) // 2
    names = [column[2:] for column in header[3 : 3 + d]]
    samples: dict[tuple[str, str], list[list[float]]] = {}
    for row in rows[1:]:
        samples.setdefault((row[0], row[1]), []).append([float(v) for v in row[2:]])
    for (run, kind), values in samples.items():
        array = np.array(values, dtype=np.float64)
        runs.setdefault(run, {})[kind] = JointTrajectory(array[:, 0], array[:, 1 : 1 + d], array[:, 1 + d :])
    return runs, names
