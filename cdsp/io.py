"""Saving and loading learned primitives as versioned, human-readable JSON files.

A model file is a single UTF-8 JSON document::

    {
      "format": "cdsp-primitive",
      "version": 1,
      "kind": "position",
      "cdsp_version": "0.1.0",
      "model": { ...  primitive.to_dict(), arrays as nested lists ... }
    }

Floats are written with ``repr``, so every float64 round-trips exactly; NaN and
infinity are written as Python's ``json`` module writes them (``NaN``, ``Infinity``).
Writes are atomic: the document goes to a temporary file in the target's directory,
is flushed and fsync-ed, then moved over the target with :func:`os.replace`. A write
that fails half-way leaves an existing file untouched.

The ``kind`` field selects the class whose ``from_dict`` rebuilds the primitive, via a
small registry (:func:`register_kind`); ``"position"`` maps to
:class:`cdsp.primitives.position.PositionPrimitive`.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import CdspError, CertificateError, ModelFileError, ParameterError

FORMAT_NAME = "cdsp-primitive"
"""Value of the ``format`` field of every model file."""

FORMAT_VERSION = 1
"""Newest file-format version this cdsp reads and the one it writes."""

_REQUIRED_KEYS = ("format", "version", "kind", "model")

# Kinds that ship with cdsp, resolved lazily (module, class name) to avoid import cycles.
_BUILTIN_KINDS: dict[str, tuple[str, str]] = {
    "position": ("cdsp.primitives.position", "PositionPrimitive"),
    "position-sd": ("cdsp.primitives.state_dependent", "StateDependentPrimitive"),
    "position-warp": ("cdsp.primitives.warped", "WarpedPrimitive"),
    "orientation": ("cdsp.primitives.orientation", "OrientationPrimitive"),
    "pose": ("cdsp.primitives.pose", "PosePrimitive"),
}
_KINDS: dict[str, type] = {}


def register_kind(kind: str, cls: type, *, replace: bool = False) -> None:
    """Register a primitive class so :func:`save` and :func:`load` can handle it.

    Args:
        kind: Name written in the file's ``kind`` field, e.g. ``"orientation"``.
        cls: Class with a ``to_dict()`` method and a ``from_dict(dict)`` classmethod.
        replace: Allow replacing a class already registered under ``kind``.

    Raises:
        ParameterError: If ``kind`` is taken by another class and ``replace`` is false, or
            ``cls`` lacks ``to_dict`` or ``from_dict``.
    """
    for method in ("to_dict", "from_dict"):
        if not callable(getattr(cls, method, None)):
            raise ParameterError(f"a primitive class needs a {method}() method; {cls!r} has none")
    known = _kinds()
    if kind in known and known[kind] is not cls and not replace:
        raise ParameterError(
            f"kind {kind!r} is already registered to {known[kind].__qualname__}; "
            "pass replace=True to override it"
        )
    _KINDS[kind] = cls


def registered_kinds() -> dict[str, type]:
    """Return a copy of the kind -> class registry (built-in kinds included)."""
    return dict(_kinds())


def nested_to_dict(primitive: Any) -> dict[str, Any]:
    """``{"kind": ..., "model": primitive.to_dict()}``, for a primitive stored inside another one."""
    return {"kind": _kind_of(primitive, Path("<nested>")), "model": primitive.to_dict()}


def nested_from_dict(data: Any) -> Any:
    """Inverse of :func:`nested_to_dict`.

    Raises:
        ParameterError: an unknown kind or a malformed entry (:func:`load` reports it with the file).
    """
    if not isinstance(data, dict) or "kind" not in data or "model" not in data:
        raise ParameterError("expected a nested primitive {'kind': ..., 'model': ...}")
    cls = _kinds().get(data["kind"])
    if cls is None:
        raise ParameterError(f"unknown nested primitive kind {data['kind']!r}")
    return cls.from_dict(data["model"])


def save(primitive: Any, path: str | os.PathLike) -> Path:
    """Save a primitive to a versioned JSON model file, atomically.

    Args:
        primitive: A registered primitive, e.g. a :class:`cdsp.primitives.position.PositionPrimitive`.
        path: Target file (conventionally ``*.json``). Its directory must exist.

    Returns:
        The path written, as a :class:`pathlib.Path`.

    Raises:
        ModelFileError: If the primitive's kind is not registered or its ``to_dict()``
            holds values that JSON cannot represent.
        OSError: If the directory does not exist or is not writable. In every failure
            case an existing file at ``path`` is left as it was.
    """
    path = Path(path)
    kind = _kind_of(primitive, path)
    try:
        model = to_jsonable(primitive.to_dict())
    except ParameterError as exc:
        raise _error(path, f"cannot save the {kind} primitive: {exc}") from exc
    document = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "kind": kind,
        "cdsp_version": _cdsp_version(),
        "model": model,
    }
    write_json_atomic(document, path)
    return path


def load(path: str | os.PathLike) -> Any:
    """Load a primitive saved by :func:`save`.

    Args:
        path: Model file.

    Returns:
        The primitive, an instance of the class registered for the file's ``kind``
        (a :class:`cdsp.primitives.position.PositionPrimitive` for ``"position"``).

    Raises:
        ModelFileError: If the file is missing or unreadable, is not JSON (e.g.
            truncated, nested too deeply, an object with a key twice), is not a cdsp model
            file, was written by a newer cdsp, lacks a required field, holds model data its
            class rejects, or fails the certificate check of :mod:`cdsp.certificates.checker` (run by
            the primitives' constructors: docs/certificate.md). The message names the file
            and says what was expected and what was found (for a certificate, the condition
            that failed).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise _error(path, "no such model file") from exc
    except IsADirectoryError as exc:
        raise _error(path, "expected a model file, got a directory") from exc
    except UnicodeDecodeError as exc:
        raise _error(path, "not a cdsp model file: not UTF-8 text (binary file?)") from exc
    except OSError as exc:
        raise _error(path, f"cannot read the model file: {exc.strerror or exc}") from exc
    if not text.strip():
        raise _error(path, "not a cdsp model file: the file is empty")
    try:
        document = json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise _error(
            path,
            f"not a cdsp model file: invalid JSON at line {exc.lineno} column {exc.colno} "
            f"({exc.msg}); the file may be truncated or corrupt",
        ) from exc
    except _DuplicateKey as exc:
        raise _error(path, f"corrupt model file: the key {exc.args[0]!r} appears twice in one object "
                     "(which value was meant is ambiguous)") from None  # fmt: skip
    except RecursionError:
        raise _error(path, "not a cdsp model file: the JSON is nested too deeply to be a model") from None
    if not isinstance(document, dict):
        raise _error(
            path, f"not a cdsp model file: expected a JSON object, got a {type(document).__name__}"
        )
    _check_header(document, path)
    cls = _kinds()[document["kind"]]
    try:
        return cls.from_dict(document["model"])
    except CertificateError as exc:  # edited or corrupted numbers: never hand the model back
        raise _error(path, f"refused: {exc}") from exc
    except RecursionError:
        raise _error(path, f"invalid {document['kind']} model data: nested too deeply") from None
    except Exception as exc:  # noqa: BLE001 - any malformed document (AttributeError, ...); not KeyboardInterrupt
        detail = f"missing key {exc}" if isinstance(exc, KeyError) else (str(exc) or type(exc).__name__)
        raise _error(path, f"invalid {document['kind']} model data: {detail}") from exc


@contextlib.contextmanager
def replacing(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces it when the block succeeds.

    Write the file at the yielded path. When the block ends normally the file is fsync-ed,
    given the target's permissions (rw-r--r-- for a new file) and moved over ``path`` with
    :func:`os.replace`; when it raises, the temporary file is removed and an existing
    ``path`` is left as it was. The one place the project writes files atomically.

    Args:
        path: The target file; its directory must exist.
        suffix: End of the temporary name (a writer may infer the format from it).
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    mode = _mode_for(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=directory)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(directory)


def write_json_atomic(obj: Any, path: str | os.PathLike, *, indent: int | None = 2) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (:func:`replacing`).

    Args:
        obj: JSON-able value; numpy arrays and scalars are converted first.
        path: Target file; its directory must exist.
        indent: Spaces per nesting level; lists of numbers stay on one line.

    Raises:
        ParameterError: If ``obj`` holds a value JSON cannot represent.
        OSError: If the file cannot be written. An existing file is then left intact
            and no temporary file is left behind.
    """
    obj = to_jsonable(obj)
    with replacing(path) as tmp, open(tmp, "w", encoding="utf-8") as handle:
        for chunk in _iter_json(obj, indent, 0):
            handle.write(chunk)
        handle.write("\n")


def to_jsonable(value: Any, _where: str = "model") -> Any:
    """Convert numpy arrays/scalars and tuples, recursively, to plain JSON values.

    Args:
        value: Nested dicts / lists / tuples of numbers, strings, bools, None and numpy
            arrays or scalars.

    Returns:
        The same structure made of dict, list, str, int, float, bool and None.

    Raises:
        ParameterError: On a value JSON cannot hold (the message gives its location).
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float)):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise ParameterError(f"{_where}: expected a numeric array, got dtype {value.dtype}")
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ParameterError(f"{_where}: expected string keys, got {key!r}")
            out[key] = to_jsonable(item, f"{_where}.{key}")
        return out
    if isinstance(value, (list, tuple)):
        return [to_jsonable(item, f"{_where}[{i}]") for i, item in enumerate(value)]
    raise ParameterError(f"{_where}: cannot store a value of type {type(value).__name__}")


def strict_jsonable(value: Any) -> Any:
    """Like :func:`to_jsonable`, with NaN and infinities replaced by None (strict JSON)."""
    value = to_jsonable(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: strict_jsonable(item) for key, item in value.items()}
    if isinstance(value, list):
        return [strict_jsonable(item) for item in value]
    return value


def _iter_json(value: Any, indent: int | None, level: int) -> Iterator[str]:
    """Yield JSON text for ``value``: nested objects indented, lists of scalars on one line.

    Scalars are encoded by :func:`json.dumps` (floats through ``repr``: exact round trip).
    """
    if isinstance(value, dict):
        if not value:
            yield "{}"
            return
        pad = "" if indent is None else "\n" + " " * (indent * (level + 1))
        yield "{"
        for i, (key, item) in enumerate(value.items()):
            yield ("," if i else "") + pad + json.dumps(key) + ": "
            yield from _iter_json(item, indent, level + 1)
        yield ("" if indent is None else "\n" + " " * (indent * level)) + "}"
    elif isinstance(value, list):
        if all(not isinstance(item, (dict, list)) for item in value):
            yield "[" + ", ".join(json.dumps(item) for item in value) + "]"
            return
        pad = "" if indent is None else "\n" + " " * (indent * (level + 1))
        yield "["
        for i, item in enumerate(value):
            yield ("," if i else "") + pad
            yield from _iter_json(item, indent, level + 1)
        yield ("" if indent is None else "\n" + " " * (indent * level)) + "]"
    else:
        yield json.dumps(value)


def _check_header(document: dict, path: Path) -> None:
    missing = [key for key in _REQUIRED_KEYS if key not in document]
    if "format" in missing:
        raise _error(path, f"not a cdsp model file: no 'format' field (expected {FORMAT_NAME!r})")
    if document["format"] != FORMAT_NAME:
        raise _error(
            path,
            f"not a cdsp model file: expected format {FORMAT_NAME!r}, got {document['format']!r}",
        )
    if missing:
        raise _error(path, f"corrupt model file: missing field(s) {', '.join(missing)}")
    version = document["version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise _error(path, f"corrupt model file: expected an integer version, got {version!r}")
    if version > FORMAT_VERSION:
        raise _error(
            path,
            f"written by a newer cdsp (version {version} > {FORMAT_VERSION}); upgrade cdsp",
        )
    if version < 1:
        raise _error(path, f"corrupt model file: expected a version >= 1, got {version}")
    kinds = _kinds()
    if document["kind"] not in kinds:
        raise _error(
            path,
            f"unknown primitive kind {document['kind']!r}; this cdsp reads "
            f"{', '.join(sorted(kinds))}",
        )
    if not isinstance(document["model"], dict):
        raise _error(
            path,
            f"corrupt model file: expected 'model' to be an object, "
            f"got {type(document['model']).__name__}",
        )


class _DuplicateKey(CdspError):
    """A JSON object with one key twice (json.loads would silently keep the last value).

    Never leaves :func:`load`, which turns it into a :class:`ModelFileError`.
    """


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _kinds() -> dict[str, type]:
    for kind, (module, name) in _BUILTIN_KINDS.items():
        if kind not in _KINDS:
            _KINDS[kind] = getattr(importlib.import_module(module), name)
    return _KINDS


def _kind_of(primitive: Any, path: Path) -> str:
    kinds = _kinds()
    for kind, cls in kinds.items():
        if type(primitive) is cls:
            return kind
    for kind, cls in kinds.items():
        if isinstance(primitive, cls):
            return kind
    raise _error(
        path,
        f"cannot save a {type(primitive).__name__}: expected one of "
        f"{', '.join(cls.__name__ for cls in kinds.values())} (see cdsp.io.register_kind)",
    )


def _error(path: Path, message: str) -> ModelFileError:
    return ModelFileError(f"{path}: {message}", path=path)


def _cdsp_version() -> str:
    import cdsp  # at call time: cdsp/__init__ may import this module

    return str(getattr(cdsp, "__version__", "unknown"))


def _mode_for(path: Path) -> int:
    """Keep an existing file's permissions; a new file gets rw-r--r--."""
    try:
        return path.stat().st_mode & 0o777
    except OSError:
        return 0o644


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
