"""Read a recording from a CSV file whose header (or a declared column list) names the columns.

The file is comma-separated text, one sample per line. Lines starting with ``#`` and blank
lines are skipped. The first line is a header when any of its cells is not a number. Cells
of skipped columns (named ``_``, or text such as a ``frame_id``) may hold anything; the used
ones must be numbers. A named column of numbers that no role reads is refused (see
:func:`~cdsp.recordings.columns.check_unused`).
An empty time cell is a missing timestamp (preprocessing drops the sample and resamples); an
empty or NaN position or quaternion cell is an error naming the line and the column.

Parsed with the standard ``csv`` module line by line, rather than ``numpy.loadtxt``, so
that every error can name the line and the column at fault.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from cdsp.exceptions import RecordingError
from cdsp.recordings.clock import UniformClock
from cdsp.recordings.columns import (
    TIME_UNITS,
    ColumnLayout,
    LayoutError,
    check_unused,
    default_layout,
    layout_from_names,
    parse_layout,
)
from cdsp.recordings.file_checks import require_regular_file
from cdsp.recordings.recording import Recording


def read_csv(
    path: str | Path,
    *,
    columns: str | None = None,
    quaternion_order: str | None = None,
    time_unit: str = "s",
    clock: UniformClock | None = None,
) -> Recording:
    """Read one recording from a CSV file.

    Args:
        path: the file.
        columns: declared column list (``"t,px,py,pz,qw,qx,qy,qz"``), replacing the header's
            names; needed for a headerless file unless it has 3 or 4 columns ``t,x1,x2[,x3]``.
        quaternion_order: ``"wxyz"`` or ``"xyzw"`` for numbered quaternion columns.
        time_unit: unit of the time column (``s``, ``ms``, ``us``, ``ns``).
        clock: the clock of a file without a time column.

    Returns:
        The raw :class:`~cdsp.recordings.recording.Recording`.

    Raises:
        RecordingError: unreadable or binary file, no data, a layout that is missing or
            does not fit, a row with the wrong number of values (a truncated file), a value
            that is not a number, NaN in a position or quaternion, a single sample.
    """
    path = Path(path)
    label = path.name

    def fail(problem: str) -> RecordingError:
        return RecordingError(f"{label}: {problem}", path=path)

    require_regular_file(path, label)  # a FIFO named x.csv would block the read forever
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise fail(f"cannot read the file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise fail("not a CSV text file (it is not UTF-8 text)") from None
    if "\x00" in text:
        raise fail("not a CSV text file (it holds NUL bytes)")
    rows: list[tuple[int, list[str]]] = []
    try:
        for line_no, line in enumerate(text.splitlines(), start=1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cells = next(csv.reader(io.StringIO(line)), [])
            rows.append((line_no, [cell.strip() for cell in cells]))
    except csv.Error as exc:
        raise fail(f"line {line_no}: malformed CSV: {exc}") from None
    if not rows:
        raise fail("the file holds no data (empty, or only comments)")
    header = None
    if not all(_is_number(cell) for cell in rows[0][1]):
        header = rows.pop(0)
    try:
        layout = _layout(header, rows, columns, quaternion_order, time_unit)
    except LayoutError as exc:
        raise fail(str(exc)) from None
    if not rows:
        raise fail("the file has a header but no data rows")
    if layout.time is None and clock is None:
        raise fail(
            f"no time column in {layout.describe()}: add one (named t or time) or declare a "
            "clock (a rate in Hz or a duration in s)"
        )
    if layout.time is not None and clock is not None:
        raise fail("the file has a time column; do not declare a clock as well")

    used = ([layout.time] if layout.time is not None else []) + list(layout.position) + list(layout.quaternion or ())
    ends_mid_row = not text.endswith(("\n", "\r"))
    table = np.empty((len(rows), len(used)))
    for r, (line_no, cells) in enumerate(rows):
        if len(cells) != layout.n_columns:
            hint = " (the file ends mid-row: truncated?)" if ends_mid_row and r == len(rows) - 1 else ""
            raise fail(f"line {line_no}: expected {layout.n_columns} values ({','.join(layout.names)}), got {len(cells)}{hint}")
        for c, index in enumerate(used):
            table[r, c] = _value(cells[index], index == layout.time, line_no, layout.names[index], fail)
    try:
        check_unused(layout, lambda index: _holds_numbers(rows, index))
    except LayoutError as exc:
        raise fail(str(exc)) from None
    offset = 0
    if layout.time is not None:
        t = table[:, 0] * TIME_UNITS[layout.time_unit]
        offset = 1
        source = f"CSV {layout.describe()}"
    else:
        t = clock.times(len(rows))
        source = f"CSV {layout.describe()}, {clock.describe()}"
    d = len(layout.position)
    position = table[:, offset : offset + d]
    quaternion = table[:, offset + d :] if layout.quaternion is not None else None
    return Recording(path=path, label=label, t=t, position=position, quaternion=quaternion, source=source)


def _layout(header, rows, columns, quaternion_order, time_unit) -> ColumnLayout:
    if columns is not None:
        layout = parse_layout(columns, quaternion_order=quaternion_order, time_unit=time_unit)
        if header is not None and len(header[1]) != layout.n_columns:
            raise LayoutError(
                f"the declared columns {columns!r} are {layout.n_columns}, the header has {len(header[1])}"
            )
        return layout
    if header is not None:
        return layout_from_names(header[1], quaternion_order=quaternion_order, time_unit=time_unit)
    n_columns = len(rows[0][1])
    layout = default_layout(n_columns)
    if layout is None:
        raise LayoutError(
            f"no header line and no declared columns for {n_columns} columns: name them in a "
            "header (e.g. t,px,py,pz,qw,qx,qy,qz) or declare them; only 3 or 4 columns "
            "default to t,x1,x2[,x3]"
        )
    return layout


def _holds_numbers(rows: list[tuple[int, list[str]]], index: int) -> bool:
    """Whether column ``index`` holds data: a number in every non-empty cell, and at least one."""
    cells = [cells[index] for _, cells in rows if cells[index] != ""]
    return bool(cells) and all(_is_number(cell) for cell in cells)


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return cell == ""  # an empty cell (a missing value) does not make a header
    return True


def _value(cell: str, is_time: bool, line_no: int, name: str, fail) -> float:
    if cell == "":
        if is_time:
            return math.nan  # a missing timestamp: preprocessing drops the sample
        raise fail(f"line {line_no}, column {name!r}: empty value")
    try:
        value = float(cell)
    except ValueError:
        raise fail(f"line {line_no}, column {name!r}: not a number: {cell[:40]!r}") from None
    if not math.isfinite(value):
        raise fail(f"line {line_no}, column {name!r}: {cell} (NaN or infinite values are not usable)")
    return value
