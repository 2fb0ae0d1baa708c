"""Read recordings from NumPy files: ``.npy`` arrays and ``.npz`` archives.

``.npy`` holds one table (n, c) or a stack of them (n_demos, n, c), one recording per
demonstration; its columns are declared (a column list such as ``"px,py,pz,qw,qx,qy,qz"``),
except for the documented default ``t,x1,x2[,x3]`` of 3 or 4 columns. A table without a time
column needs a declared clock. ``.npz`` holds either one such array, or named arrays:
``t`` (n,) [s] and ``x`` or ``position`` (n, d), optionally ``quaternion_wxyz`` or
``quaternion_xyzw`` (n, 4) (a plain ``quaternion`` needs a declared order); any other array
in such an archive is refused, not ignored (data the user saved would not be learned).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from cdsp.exceptions import RecordingError
from cdsp.recordings.clock import UniformClock
from cdsp.recordings.columns import (
    TIME_UNITS,
    LayoutError,
    check_unused,
    default_layout,
    parse_layout,
)
from cdsp.recordings.file_checks import require_regular_file
from cdsp.recordings.recording import Recording
from cdsp.spaces import quaternion as quat

_QUATERNION_KEYS = {"quaternion_wxyz": "wxyz", "quaternion_xyzw": "xyzw", "quaternion": None}

#: Largest ratio of the arrays' size in memory to the file's size (plus :data:`_SLACK_BYTES`).
#: Compressed archives of recordings expand a few times; far more is a zip bomb, and a
#: ``.npy`` header that declares more bytes than the file holds is a corrupt file. Either would
#: make ``np.load`` allocate without bound before failing.
MAX_EXPANSION = 100
_SLACK_BYTES = 1 << 20


def read_numpy(
    path: str | Path,
    *,
    columns: str | None = None,
    quaternion_order: str | None = None,
    time_unit: str = "s",
    clock: UniformClock | None = None,
) -> list[Recording]:
    """Read the recordings of a ``.npy`` or ``.npz`` file.

    Args:
        path: the file.
        columns: declared column list of a table (``"t,px,py,pz,qw,qx,qy,qz"``).
        quaternion_order: ``"wxyz"`` or ``"xyzw"`` (numbered columns, or a ``quaternion`` array).
        time_unit: unit of the time column or ``t`` array.
        clock: the clock of a table without a time column (required then).

    Returns:
        One recording per table: a (n_demos, n, c) stack gives n_demos recordings labelled
        ``name[i]``.

    Raises:
        RecordingError: unreadable file, pickled objects, non-numeric or wrongly shaped
            arrays, an undeclared layout, NaN, a single sample.
    """
    path = Path(path)

    def fail(problem: str) -> RecordingError:
        return RecordingError(f"{path.name}: {problem}", path=path)

    require_regular_file(path)  # a FIFO would block np.load forever
    try:
        _check_declared_sizes(path, fail)
    except RecordingError:
        raise
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise fail(f"cannot read the NumPy file: {exc}") from None
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as archive:
                arrays = {name: archive[name] for name in archive.files}
        else:
            arrays = {"": np.load(path, allow_pickle=False)}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise fail(f"cannot read the NumPy file: {exc}") from None
    if path.suffix.lower() == ".npz":
        if "t" in arrays and ({"x", "position"} & set(arrays)):
            return [_named_arrays(path, arrays, quaternion_order, time_unit, clock, fail)]
        if len(arrays) != 1:
            raise fail(
                "expected arrays 't' and 'x' (or 'position', optionally 'quaternion_wxyz' / "
                f"'quaternion_xyzw'), or a single array, got {sorted(arrays)}"
            )
    (table,) = arrays.values()
    return _tables(path, np.asarray(table), columns, quaternion_order, time_unit, clock, fail)


def _declared_bytes(stream) -> tuple[int, tuple[int, ...]]:
    """Bytes and shape a ``.npy`` header declares, read without loading the array."""
    version = np.lib.format.read_magic(stream)
    read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, _, dtype = read_header(stream)
    return int(np.prod(shape, dtype=object)) * dtype.itemsize, shape


def _check_declared_sizes(path: Path, fail) -> None:
    """Refuse arrays larger than the file can hold (corrupt header) or than a bounded multiple of it
    (zip bomb), before anything is allocated."""
    file_size = path.stat().st_size
    if path.suffix.lower() == ".npz":
        with zipfile.ZipFile(path) as archive:
            members = [(info, archive.open(info)) for info in archive.infolist()]
            declared = []
            for info, stream in members:
                with stream:
                    size, shape = _declared_bytes(stream)
                    if size > info.file_size:
                        raise fail(f"array {info.filename!r} declares shape {shape} ({size} bytes) but holds {info.file_size}: a corrupt archive")
                declared.append(size)
        total = sum(declared)
    else:
        with open(path, "rb") as stream:
            total, shape = _declared_bytes(stream)
            if total > file_size - stream.tell():
                raise fail(f"the header declares shape {shape} ({total} bytes) but the file holds {file_size - stream.tell()}: truncated or corrupt")
    if total > MAX_EXPANSION * file_size + _SLACK_BYTES:
        raise fail(f"the arrays would take {total / 2**20:.4g} MiB from a file of {file_size / 2**20:.4g} MiB, more than "
                   f"{MAX_EXPANSION} times its size: a zip bomb or a corrupt archive")


def _tables(path, table, columns, quaternion_order, time_unit, clock, fail) -> list[Recording]:
    if table.dtype.kind not in "biuf":
        raise fail(f"expected an array of numbers, got dtype {table.dtype}")
    if table.ndim not in (2, 3):
        raise fail(f"expected an array of shape (n, c) or (n_demos, n, c), got {table.shape}")
    n_columns = table.shape[-1]
    try:
        if columns is not None:
            layout = parse_layout(columns, quaternion_order=quaternion_order, time_unit=time_unit)
        else:
            layout = default_layout(n_columns)
    except LayoutError as exc:
        raise fail(str(exc)) from None
    if layout is None:
        raise fail(
            f"expected an array of shape (n, 3) or (n, 4) (columns t, x1..xd), got {table.shape}; "
            "for other tables declare the columns, e.g. 't,px,py,pz,qw,qx,qy,qz' or, "
            "with a declared clock, 'px,py,pz,qw,qx,qy,qz'"
        )
    if layout.n_columns != n_columns:
        raise fail(f"the declared columns {','.join(layout.names)} are {layout.n_columns}, the array has {n_columns} ({table.shape})")
    try:
        check_unused(layout, lambda index: True)  # every column of a numeric array is data
    except LayoutError as exc:
        raise fail(str(exc)) from None
    if layout.time is None and clock is None:
        raise fail(f"no time column in {layout.describe()}: declare a clock (a rate in Hz or a duration in s)")
    if layout.time is not None and clock is not None:
        raise fail("the array has a time column; do not declare a clock as well")
    stack = table[None] if table.ndim == 2 else table
    source = f"NumPy {layout.describe()}" + (f", {clock.describe()}" if clock is not None else "")
    recordings = []
    for i, rows in enumerate(stack):
        rows = np.asarray(rows, dtype=np.float64)
        label = path.name if table.ndim == 2 else f"{path.name}[{i}]"
        if layout.time is not None:
            t = rows[:, layout.time] * TIME_UNITS[layout.time_unit]
            bad = np.flatnonzero(np.isinf(t) | np.isnan(t))
            if bad.size and not np.all(np.isnan(t[bad])):
                raise RecordingError(f"{label}: time holds inf at sample {int(bad[0])}", path=path)
        else:
            t = clock.times(rows.shape[0])
        q = rows[:, list(layout.quaternion)] if layout.quaternion is not None else None
        recordings.append(
            Recording(path=path, label=label, t=t, position=rows[:, list(layout.position)], quaternion=q, source=source)
        )
    return recordings


def _named_arrays(path, arrays, quaternion_order, time_unit, clock, fail) -> Recording:
    if clock is not None:
        raise fail("the archive has a 't' array; do not declare a clock as well")
    if time_unit not in TIME_UNITS:
        raise fail(f"time unit must be one of {', '.join(TIME_UNITS)}, got {time_unit!r}")
    unread = sorted(set(arrays) - {"t", "x", "position", *_QUATERNION_KEYS})
    if unread:  # data the user saved would silently not be learned (e.g. an 'xdot' array)
        raise fail(
            f"array(s) {', '.join(repr(name) for name in unread)} are not read (only 't', 'x' or "
            "'position', and one quaternion array are): velocities are computed from the positions; "
            "save the archive without them to learn from the others"
        )
    keys = [key for key in _QUATERNION_KEYS if key in arrays]
    if len(keys) > 1:
        raise fail(f"expected one quaternion array, got {keys}")
    if "x" in arrays and "position" in arrays:
        raise fail("expected one position array, got both 'x' and 'position'")
    for name, array in arrays.items():
        if np.asarray(array).dtype.kind not in "biuf":
            raise fail(f"array {name!r}: expected numbers, got dtype {array.dtype}")
    t = np.asarray(arrays["t"], dtype=np.float64)
    if t.ndim != 1:
        raise fail(f"expected array 't' of shape (n,), got {t.shape}")
    position = np.asarray(arrays.get("position", arrays.get("x")), dtype=np.float64)
    q = None
    source = "NumPy arrays t, " + ("position" if "position" in arrays else "x")
    if keys:
        key = keys[0]
        order = _QUATERNION_KEYS[key]
        if order is None:
            order = quaternion_order
            if order not in ("wxyz", "xyzw"):
                raise fail("array 'quaternion' does not say which component is the scalar: "
                           "name it quaternion_wxyz or quaternion_xyzw, or declare the order")
        elif quaternion_order is not None and quaternion_order != order:
            raise fail(f"array {key!r} is {order}, but quaternion order {quaternion_order} was declared")
        q = np.asarray(arrays[key], dtype=np.float64)
        if q.ndim != 2 or q.shape[-1] != 4:
            raise fail(f"expected array {key!r} of shape (n, 4), got {q.shape}")
        if order == "xyzw":
            q = quat.from_xyzw(q)
        source += f", {key} ({order})"
    t = t * TIME_UNITS[time_unit]
    if time_unit != "s":
        source += f" (time in {time_unit})"
    return Recording(path=path, label=path.name, t=t, position=position, quaternion=q, source=source)
