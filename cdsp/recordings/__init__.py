"""Bring your own recordings: CSV, NumPy and ROS bag files in, clean demonstrations out.

Two layers:

- **Readers** turn one file into raw :class:`Recording` s, exactly as stored:
  :func:`read_csv`, :func:`read_numpy`, :func:`read_bag` (or :func:`load_recordings`,
  which picks by file type). Column layouts are declared (:mod:`.columns`), never guessed.
- **Preprocessing** (:func:`preprocess`, options in :class:`Preprocessing`) makes each into a
  :class:`~cdsp.Demonstration` or :class:`~cdsp.PoseDemonstration`, and :func:`check_goals`
  checks or aligns their goals; every step is written to a :class:`ReadReport`.

:func:`read_recordings` does all of it::

    from cdsp.recordings import Preprocessing, UniformClock, read_recordings

    demos, report = read_recordings(
        ["pouring.npy"], columns="px,py,pz,qw,qx,qy,qz", clock=UniformClock(duration_s=10.0),
        preprocessing=Preprocessing(position_scale=0.01), kind="pose",
    )
    print(report)

Every failure is a :class:`~cdsp.exceptions.RecordingError` naming the file and the problem.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from cdsp._keywords import check_keywords, keyword_names
from cdsp.data.demonstration import Demonstration
from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import RecordingError
from cdsp.recordings.clock import UniformClock
from cdsp.recordings.columns import ColumnLayout, layout_from_names, parse_layout
from cdsp.recordings.csv_files import read_csv
from cdsp.recordings.goals import check_goals
from cdsp.recordings.numpy_files import read_numpy
from cdsp.recordings.preprocess import KINDS, Preprocessing, preprocess
from cdsp.recordings.recording import Recording
from cdsp.recordings.report import ReadReport, RecordingReport
from cdsp.recordings.rosbag import is_bag, read_bag

__all__ = [
    "ColumnLayout",
    "KINDS",
    "Preprocessing",
    "ReadReport",
    "Recording",
    "RecordingError",
    "RecordingReport",
    "UniformClock",
    "check_goals",
    "layout_from_names",
    "load_recordings",
    "parse_layout",
    "preprocess",
    "read_bag",
    "read_csv",
    "read_numpy",
    "read_recording",
    "read_recordings",
]

#: File types the readers accept (a ROS 2 bag may also be given as its folder).
SUFFIXES = (".csv", ".npy", ".npz", ".bag", ".db3", ".mcap")


def load_recordings(
    path: str | os.PathLike,
    *,
    columns: str | None = None,
    quaternion_order: str | None = None,
    time_unit: str = "s",
    clock: UniformClock | None = None,
    topic: str | None = None,
    bag_clock: str = "auto",
) -> list[Recording]:
    """Read the raw recordings of one file, choosing the reader by its type.

    Args:
        path: a ``.csv``, ``.npy`` or ``.npz`` file, a ROS 1 ``.bag``, or a ROS 2 bag
            (its folder, or the ``.db3`` / ``.mcap`` file in it).
        columns: declared column list for tables (``"t,px,py,pz,qw,qx,qy,qz"``).
        quaternion_order: ``"wxyz"`` or ``"xyzw"`` where the names do not say.
        time_unit: unit of a time column (``s``, ``ms``, ``us``, ``ns``).
        clock: the uniform clock of tables without a time column.
        topic: the bag topic to read.
        bag_clock: ``"auto"``, ``"header"`` or ``"bag"`` (see :func:`read_bag`).

    Returns:
        One recording, or several for a stacked ``.npy`` (n_demos, n, c).

    Raises:
        RecordingError: a missing file, an unknown type, options that do not apply to
            it, or any reader error.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such demonstration file", path=path)
    if is_bag(path):
        if columns is not None or clock is not None or quaternion_order is not None:
            raise RecordingError(
                f"{path}: a bag's messages name their fields: declared columns, clock or "
                "quaternion order do not apply", path=path,
            )
        return [read_bag(path, topic=topic, clock=bag_clock)]
    if path.is_dir():
        raise RecordingError(f"{path}: a folder that is not a ROS 2 bag (no metadata.yaml)", path=path)
    if topic is not None:
        raise RecordingError(f"{path}: a topic applies to bags only", path=path)
    suffix = path.suffix.lower()
    options = dict(columns=columns, quaternion_order=quaternion_order, time_unit=time_unit, clock=clock)
    if suffix == ".csv":
        return [read_csv(path, **options)]
    if suffix in (".npy", ".npz"):
        return read_numpy(path, **options)
    raise RecordingError(
        f"{path}: expected a .csv, .npy or .npz demonstration file, got '{suffix}' "
        "(or a ROS bag: a .bag file, a ROS 2 bag folder or its .db3 / .mcap file)",
        path=path,
    )


def read_recordings(
    paths: Sequence[str | os.PathLike],
    *,
    kind: str | None = None,
    preprocessing: Preprocessing = Preprocessing(),
    align_goals: bool = False,
    max_goal_spread: float | None = None,
    max_goal_angle: float | None = None,
    move_goals: bool = True,
    **reader_options: object,
) -> tuple[list[Demonstration | PoseDemonstration], ReadReport]:
    """Read, clean and goal-check the demonstrations of several files.

    Args:
        paths: the files (each may hold several recordings).
        kind: ``"position"``, ``"orientation"`` or ``"pose"``; ``None`` takes ``"pose"``
            when every recording holds quaternions, else ``"position"``.
        preprocessing: the steps to apply to each recording.
        align_goals: move the demonstrations onto their mean goal (within the thresholds).
        max_goal_spread: threshold of the alignment [data units, after unit conversion].
        max_goal_angle: threshold of the alignment [rad].
        move_goals: with ``align_goals``, return the demonstrations moved onto the mean goal
            (default); False only checks the spread against the thresholds and reports it,
            leaving the alignment to a fit given ``align_goals=True``, which then records
            the spread in the model (as ``cdsp fit --align-goals`` does).
        **reader_options: passed to :func:`load_recordings` (columns, clock, topic, ...).

    Returns:
        ``(demonstrations, report)``: :class:`~cdsp.Demonstration` s for ``"position"``,
        :class:`~cdsp.PoseDemonstration` s otherwise.

    Raises:
        RecordingError: any reader, preprocessing or goal-check error.
        ParameterError: a keyword that neither this function nor :func:`load_recordings`
            takes (the error lists the valid ones).
    """
    check_keywords("read_recordings", reader_options, keyword_names(read_recordings, exclude=("paths",)) + _reader_keywords())
    if not paths:
        raise RecordingError("expected at least one recording file, got none", path=None)
    recordings = [recording for path in paths for recording in load_recordings(path, **reader_options)]
    if kind is None:
        kind = "pose" if all(r.has_orientation for r in recordings) else "position"
    report = ReadReport(kind=kind)
    demos = []
    for recording in recordings:
        demo, entry = preprocess(recording, preprocessing, kind=kind)
        demos.append(demo)
        report.recordings.append(entry)
    demos, lines = check_goals(
        demos, kind, align=align_goals, max_spread=max_goal_spread, max_angle=max_goal_angle,
        paths=[r.path for r in recordings], move=move_goals,
    )
    report.goals.extend(lines)
    return demos, report


def read_recording(
    path: str | os.PathLike, **options: object
) -> tuple[list[Demonstration | PoseDemonstration], ReadReport]:
    """:func:`read_recordings` of one file (which may hold several recordings)."""
    check_keywords("read_recording", options, keyword_names(read_recordings, exclude=("paths",)) + _reader_keywords())
    return read_recordings([path], **options)


def _reader_keywords() -> tuple[str, ...]:
    """The keywords :func:`read_recordings` passes on to :func:`load_recordings`."""
    return keyword_names(load_recordings, exclude=("path",))
