"""Declared column layouts: which column of a recorded table holds time, position, quaternion.

A layout is always declared, never guessed: by a CSV header that names the columns, or by a
column list such as ``"t,px,py,pz,qw,qx,qy,qz"`` given with a headerless file. Names are
matched case-insensitively after dropping a unit in brackets (``"t [s]"``) and treating
``. / - space`` as ``_``, so ``field.pose.orientation.w`` (``rostopic echo -p``) reads as a
quaternion's w. Quaternions named by component (``qw``, ``orientation_x``, ...) carry their
order in the names; numbered ones (``q0..q3``, ``q1..q4``) need ``quaternion_order``.
Columns named ``_`` (or without a name) are skipped, and listed in :meth:`ColumnLayout.describe`.
A column with another name that no role matches is *unused*: the readers refuse it when it
holds numbers (declared data that would silently not be learned, e.g. ``x4..x7`` of a 7-D
table), see :func:`check_unused`, and only skip it when it holds text (e.g. a ``frame_id``).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Sequence

from cdsp.exceptions import ParameterError

#: Accepted quaternion orders: cdsp's scalar-first and ROS / scipy's scalar-last.
QUATERNION_ORDERS = ("wxyz", "xyzw")

#: Seconds per unit of the accepted time units.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

_TIME_NAMES = {"t", "time", "timestamp", "stamp", "secs"}
_POSITION_PREFIXES = {"p", "pos", "position", "translation", "trans", "t"}
_QUATERNION_PREFIXES = {"q", "quat", "quaternion", "orientation", "rotation", "rot"}
_UNIT = re.compile(r"\s*[\[(]\s*([a-zA-Zµ]+)\s*[\])]\s*$")


class LayoutError(ParameterError):
    """A column list that does not describe a usable layout (the readers add the file name)."""


@dataclasses.dataclass(frozen=True)
class ColumnLayout:
    """Indices of the columns of a recorded table.

    Attributes:
        n_columns: number of columns the table must have.
        names: the column names as declared (header or column list).
        time: index of the time column, or ``None`` (then a clock must be declared).
        position: indices of the position coordinates (x, y[, z]); 2 or 3 of them.
        quaternion: indices of the quaternion's (w, x, y, z), or ``None``.
        quaternion_order: the order the file stores them in, ``"wxyz"``, ``"xyzw"``, or
            ``"named"`` when the names say which column is which component.
        time_unit: unit of the time column, a key of :data:`TIME_UNITS`.
        ignored: names of the columns that are not used.
        unused: indices of the ignored columns that have a name other than ``_`` (see
            :func:`check_unused`).
    """

    n_columns: int
    names: tuple[str, ...]
    time: int | None
    position: tuple[int, ...]
    quaternion: tuple[int, int, int, int] | None
    quaternion_order: str | None
    time_unit: str
    ignored: tuple[str, ...] = ()
    unused: tuple[int, ...] = ()

    def describe(self) -> str:
        """One line for reports, e.g. ``columns t,px,py,pz,qw,qx,qy,qz (time in s)``."""
        text = "columns " + ",".join(self.names)
        if self.time is not None:
            text += f" (time in {self.time_unit})"
        if self.quaternion_order in QUATERNION_ORDERS:
            text += f", quaternion order {self.quaternion_order}"
        if self.ignored:
            text += f", ignored {','.join(self.ignored)}"
        return text


def parse_layout(text: str, *, quaternion_order: str | None = None, time_unit: str = "s") -> ColumnLayout:
    """The layout of a comma-separated column list such as ``"t,px,py,pz,qw,qx,qy,qz"``."""
    names = [name.strip() for name in text.split(",")]
    return layout_from_names(names, quaternion_order=quaternion_order, time_unit=time_unit)


def default_layout(n_columns: int) -> ColumnLayout | None:
    """The documented default of headerless position files: ``t,x1,x2[,x3]`` for 3 or 4 columns."""
    if n_columns not in (3, 4):
        return None
    return layout_from_names(["t"] + [f"x{i + 1}" for i in range(n_columns - 1)])


def layout_from_names(
    names: Sequence[str], *, quaternion_order: str | None = None, time_unit: str = "s"
) -> ColumnLayout:
    """Build the layout of a table whose columns have these names.

    Args:
        names: one name per column (a CSV header, or a declared column list).
        quaternion_order: ``"wxyz"`` or ``"xyzw"``; needed for numbered quaternion columns,
            and checked against the names when they name the components.
        time_unit: unit of the time column (a unit in the header, ``"t [ms]"``, must agree).

    Raises:
        LayoutError: duplicate roles, 1 or more than 3 position columns, an incomplete
            quaternion, an undeclared or conflicting quaternion order, no position column.
    """
    if quaternion_order is not None and quaternion_order not in QUATERNION_ORDERS:
        raise LayoutError(f"quaternion order must be one of {', '.join(QUATERNION_ORDERS)}, got {quaternion_order!r}")
    if time_unit not in TIME_UNITS:
        raise LayoutError(f"time unit must be one of {', '.join(TIME_UNITS)}, got {time_unit!r}")
    roles: dict[str, int] = {}
    numbered: dict[int, int] = {}
    ignored: list[str] = []
    unused: list[int] = []
    header_unit: str | None = None
    for index, raw in enumerate(names):
        unit_match = _UNIT.search(raw)
        unit = unit_match.group(1).lower().replace("µ", "u") if unit_match else None
        role = _role(raw[: unit_match.start()] if unit_match else raw)
        if role is None:
            ignored.append(raw.strip() or f"<column {index + 1}>")
            if raw.strip() not in ("", "_"):
                unused.append(index)
            continue
        if role.startswith("q#"):
            numbered[int(role[2:])] = index
            continue
        if role in roles:
            raise LayoutError(f"columns {names[roles[role]]!r} and {raw!r} both name {_ROLE_TEXT[role]}")
        roles[role] = index
        if role == "t" and unit is not None:
            header_unit = unit
    if header_unit is not None:
        if header_unit not in TIME_UNITS:
            raise LayoutError(f"time column unit [{header_unit}] is not one of {', '.join(TIME_UNITS)}")
        if time_unit != "s" and time_unit != header_unit:
            raise LayoutError(f"the header says time is in {header_unit}, but time unit {time_unit} was declared")
        time_unit = header_unit

    position = tuple(roles[axis] for axis in ("px", "py", "pz") if axis in roles)
    if [axis for axis in ("px", "py", "pz") if axis in roles] not in (["px", "py"], ["px", "py", "pz"]):
        present = ",".join(names[i] for i in position) or "none"
        raise LayoutError(f"expected position columns x,y or x,y,z, got {present}")

    named_q = [c for c in ("qw", "qx", "qy", "qz") if c in roles]
    quaternion: tuple[int, int, int, int] | None = None
    order: str | None = None
    if named_q and numbered:
        raise LayoutError("quaternion columns are both named by component and numbered")
    if named_q:
        if len(named_q) != 4:
            raise LayoutError(f"incomplete quaternion: got columns for {','.join(c[1] for c in named_q)} only")
        quaternion = (roles["qw"], roles["qx"], roles["qy"], roles["qz"])
        order = "named"
        if quaternion_order is not None:
            stored = "".join(sorted("wxyz", key=lambda c: roles["q" + c]))
            if stored != quaternion_order:
                raise LayoutError(
                    f"the header names the quaternion columns in the order {stored}, "
                    f"but quaternion order {quaternion_order} was declared"
                )
            order = quaternion_order
    elif numbered:
        first = min(numbered)
        if sorted(numbered) != list(range(first, first + 4)) or first not in (0, 1):
            raise LayoutError(f"expected 4 numbered quaternion columns q0..q3 or q1..q4, got {sorted(numbered)}")
        if quaternion_order is None:
            raise LayoutError(
                "numbered quaternion columns do not say which is the scalar part: "
                "declare the quaternion order wxyz or xyzw"
            )
        columns = [numbered[first + k] for k in range(4)]
        by_component = dict(zip(quaternion_order, columns))
        quaternion = (by_component["w"], by_component["x"], by_component["y"], by_component["z"])
        order = quaternion_order
    return ColumnLayout(
        n_columns=len(names),
        names=tuple(name.strip() for name in names),
        time=roles.get("t"),
        position=position,
        quaternion=quaternion,
        quaternion_order=order,
        time_unit=time_unit,
        ignored=tuple(ignored),
        unused=tuple(unused),
    )


def check_unused(layout: ColumnLayout, holds_numbers: Callable[[int], bool]) -> None:
    """Refuse named columns that hold numbers but have no role: data that would not be learned.

    A table ``t,x1,...,x7`` has 7 coordinates, of which a layout can read 3; dropping the other
    4 silently would learn another motion than the one recorded. Learning from a subset is
    asked for explicitly, by naming the skipped columns ``_`` in a declared column list.

    Args:
        layout: the table's layout.
        holds_numbers: whether the column of this index holds numbers (every cell a number).

    Raises:
        LayoutError: naming the unused columns and the column list that skips them.
    """
    numeric = [i for i in layout.unused if holds_numbers(i)]
    if not numeric:
        return
    names = ",".join(layout.names[i] for i in numeric)
    subset = ",".join("_" if i in numeric else name for i, name in enumerate(layout.names))
    raise LayoutError(
        f"column(s) {names} hold numbers but are not read (only time, 2 or 3 position "
        f"coordinates and a quaternion are): the model would not learn them. To learn from "
        f"a subset, declare the columns with '_' for those to skip: columns={subset!r} "
        f"(cdsp fit --columns {subset})"
    )


_ROLE_TEXT = {
    "t": "time", "px": "position x", "py": "position y", "pz": "position z",
    "qw": "quaternion w", "qx": "quaternion x", "qy": "quaternion y", "qz": "quaternion z",
}


def _role(name: str) -> str | None:
    """``"t"``, ``"px".."pz"``, ``"qw".."qz"``, ``"q#<k>"`` (numbered quaternion) or None."""
    key = re.sub(r"[\s./:\-]+", "_", name.strip().lower()).strip("_%")
    if not key or key == "_":
        return None
    tokens = [token for token in key.split("_") if token]
    last = tokens[-1]
    prefix = tokens[-2] if len(tokens) > 1 else ""
    if key in _TIME_NAMES or last in ("time", "timestamp", "stamp") or key in ("time_s", "t_s"):
        return "t"
    if len(tokens) == 1:
        if last in ("x", "y", "z"):
            return "p" + last
        if re.fullmatch(r"x[123]", last):
            return "p" + "xyz"[int(last[1]) - 1]
        if re.fullmatch(r"[pt][xyz]", last):
            return "p" + last[1]
        if re.fullmatch(r"q[wxyz]", last):
            return last
        if re.fullmatch(r"q[0-4]", last):
            return "q#" + last[1]
        return None
    if last in ("x", "y", "z") and prefix in _POSITION_PREFIXES:
        return "p" + last
    if last in ("w", "x", "y", "z") and prefix in _QUATERNION_PREFIXES:
        return "q" + last
    return None
