"""What a path must be before a reader opens it: a regular file, or a ROS 2 bag folder of them.

Opening a FIFO (named pipe), a character device or a socket blocks until a writer appears, or
reads forever: a reader handed ``x.csv`` that is a FIFO would hang. ``stat`` says what a path is
without opening it, so anything that is not a regular file is refused first, with the error
naming the path and what it is.
"""

from __future__ import annotations

import stat
from pathlib import Path

from cdsp.exceptions import RecordingError

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _what(mode: int) -> str:
    return next((text for test, text in _KINDS if test(mode)), "not a regular file")


def require_regular_file(path: Path, label: str | None = None) -> None:
    """Raise a :class:`RecordingError` unless ``path`` is (a symbolic link to) a regular file.

    Args:
        path: the file a reader is about to open.
        label: the name to start the message with (default the file name).
    """
    label = path.name if label is None else label
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise RecordingError(f"{label}: no such file", path=path) from None
    except OSError as exc:
        raise RecordingError(f"{label}: cannot read the file: {exc.strerror or exc}", path=path) from None
    if not stat.S_ISREG(mode):
        raise RecordingError(f"{label}: {_what(mode)}, not a regular file: expected a recording file", path=path)


def require_bag_folder(folder: Path, label: str | None = None) -> None:
    """Raise a :class:`RecordingError` unless ``folder`` is a folder that holds regular files only
    (a ROS 2 bag: ``metadata.yaml`` and its ``.db3`` / ``.mcap`` files)."""
    label = folder.name if label is None else label
    try:
        entries = sorted(folder.iterdir())
    except OSError as exc:
        raise RecordingError(f"{label}: cannot read the bag folder: {exc.strerror or exc}", path=folder) from None
    for entry in entries:
        mode = entry.stat().st_mode if entry.exists() else 0
        if not stat.S_ISREG(mode):
            what = "a broken link" if mode == 0 else _what(mode)
            raise RecordingError(
                f"{label}: {entry.name} in the bag folder is {what}, not a regular file: "
                "a ROS 2 bag folder holds only its metadata.yaml and data files",
                path=folder,
            )
