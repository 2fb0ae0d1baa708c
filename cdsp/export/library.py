"""An export's shared library, loaded through ctypes and called on NumPy arrays.

:class:`CompiledLibrary` reads the export's manifest (:mod:`cdsp.export.manifest`), checks
the files against it (the model file's SHA-256, also compiled into the library, and the
library's own), loads ``libNAME.so`` and binds each generated function. Two ways to call one:

- :meth:`CompiledLibrary.evaluate`: any number of states at once (the ``_batch`` form, one C
  loop), arrays in, arrays out;
- :meth:`CompiledLibrary.caller`: a function for one state at a time with its run-time
  parameters (the goal) bound, preallocated buffers and no argument parsing: what a control
  tick calls, about a microsecond per call.

:func:`compile_primitive` exports a primitive into a temporary folder, builds it and loads it.
"""

from __future__ import annotations

import ctypes
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import ExportError, ParameterError
from cdsp.export.c_api import ABI_VERSION
from cdsp.export.manifest import Manifest, sha256_of


def make_caller(function: Any, entry: dict[str, Any], parameters: dict[str, np.ndarray]) -> Callable[..., tuple[np.ndarray, ...]]:
    """One generated function for one state at a time, its parameters (the goal) bound.

    ``function`` is the function's packed form (``NAME_<entry>_packed(in, out)``: every input in
    one array, every output in another). The returned ``call(*states)`` copies the per-state
    inputs into views of the preallocated input array, calls it and returns its outputs (a
    tuple, one array per output, fresh copies). Specialised for one or two state inputs: no
    loop, no argument parsing, one ctypes call with two pointers, about a microsecond. Not
    thread-safe (its buffers are shared between calls): give each thread its own.
    """
    packed_in = np.zeros(sum(a["size"] for a in entry["inputs"]))
    packed_out = np.zeros(sum(a["size"] for a in entry["outputs"]))
    views, start = {}, 0
    for argument in entry["inputs"]:
        views[argument["name"]] = packed_in[start:start + argument["size"]]
        start += argument["size"]
    for key, value in parameters.items():
        views[key][:] = value
    states = [views[a["name"]] for a in entry["inputs"] if a["per_state"]]
    bounds, start = [], 0
    for argument in entry["outputs"]:
        bounds.append((start, start + argument["size"]))
        start += argument["size"]
    pointers = (ctypes.c_void_p(packed_in.ctypes.data), ctypes.c_void_p(packed_out.ctypes.data))
    pointer_in, pointer_out = pointers
    name = entry["name"]

    def refuse(given: tuple[Any, ...]) -> ParameterError:
        wanted = ", ".join(f"{a['name']} ({a['size']} numbers)" for a in entry["inputs"] if a["per_state"])
        return ParameterError(f"{name} takes {wanted}, got {given!r}")

    def failed() -> ExportError:
        return ExportError(f"the compiled function {name} failed")

    def outputs() -> tuple[np.ndarray, ...]:
        copy = packed_out.copy()
        return tuple([copy[low:high] for low, high in bounds])

    if len(states) == 1 and len(bounds) == 1:
        (s0,) = states

        def call(x: Any) -> tuple[np.ndarray, ...]:
            try:
                s0[:] = x
            except (ValueError, TypeError):
                raise refuse((x,)) from None
            if function(pointer_in, pointer_out):
                raise failed()
            return (packed_out.copy(),)

    elif len(states) == 2 and len(bounds) == 2:
        (s0, s1), ((_, split), _) = states, bounds
        o0, o1 = packed_out[:split], packed_out[split:]  # copied out one by one: no slicing of a copy per call

        def call(x: Any, y: Any) -> tuple[np.ndarray, ...]:
            try:
                s0[:] = x
                s1[:] = y
            except (ValueError, TypeError):
                raise refuse((x, y)) from None
            if function(pointer_in, pointer_out):
                raise failed()
            return o0.copy(), o1.copy()

    else:

        def call(*given: Any) -> tuple[np.ndarray, ...]:
            if len(given) != len(states):
                raise refuse(given)
            try:
                for buffer, value in zip(states, given):
                    buffer[:] = value
            except (ValueError, TypeError):
                raise refuse(given) from None
            if function(*pointers):
                raise failed()
            return outputs()

    call.buffers = (packed_in, packed_out)  # the C function reads them through `pointers`: keep them alive
    return call


class CompiledLibrary:
    """The built library of an export folder (``cdsp export MODEL --to c DIR`` or :func:`cdsp.export.export_c`).

    Args:
        directory: the export folder.
        model: a model file that the export must have been made from (its SHA-256 must match).

    Raises:
        ExportError: not an export folder, an export built without its library, files that
            changed after the export (the model file, the library), a library of another
            model or calling convention.
    """

    def __init__(self, directory: str | os.PathLike, *, model: str | os.PathLike | None = None) -> None:
        self._directory = Path(directory)
        manifest = Manifest.read(self._directory)
        self._manifest = manifest
        if manifest.library is None:
            raise ExportError(f"{directory}: the export has no library (exported with --no-build); build it with 'make' "
                              "there, or export again", path=directory)  # fmt: skip
        for file_name in (manifest.model_file, manifest.library):
            path = self._directory / file_name
            if not path.is_file():
                raise ExportError(f"{path}: missing from the export folder", path=path)
            if sha256_of(path) != manifest.files.get(file_name):
                raise ExportError(f"{path}: changed after the export (its SHA-256 is not the manifest's): "
                                  "export the model again", path=path)  # fmt: skip
        if model is not None and not Path(model).is_file():
            raise ExportError(f"{model}: no such model file", path=model)
        if model is not None and sha256_of(Path(model)) != manifest.model_sha256:
            raise ExportError(f"{directory}: exported from another model file than {model} (SHA-256 differs)", path=directory)
        library = _load_private_copy(self._directory / manifest.library)
        self._library = library
        try:
            self._bind(library, manifest)
        except AttributeError as exc:  # a symbol the manifest names is not in the library
            raise ExportError(f"{self._directory / manifest.library}: not the library of this export ({exc})",
                              path=self._directory) from None  # fmt: skip
        self._primitive: Any = None
        self._temporary: tempfile.TemporaryDirectory | None = None

    def _bind(self, library: ctypes.CDLL, manifest: Manifest) -> None:
        """Check the library's identity against the manifest and bind its functions' types."""
        name = manifest.name
        checks = (("abi_version", ctypes.c_int, ABI_VERSION), ("kind", ctypes.c_char_p, manifest.kind.encode()),
                  ("model_sha256", ctypes.c_char_p, manifest.model_sha256.encode()))  # fmt: skip
        for what, restype, expected in checks:
            function = getattr(library, f"{name}_{what}")
            function.restype, function.argtypes = restype, []
            found = function()
            if found != expected:
                raise ExportError(f"{self._directory / manifest.library}: its {what} is {found!r}, the manifest says "
                                  f"{expected!r}: the library was not built from this export", path=self._directory)
        self._packed: dict[str, Any] = {}
        self._batches: dict[str, Any] = {}
        for entry in manifest.entry_points:
            count = len(entry["inputs"]) + len(entry["outputs"])
            packed = getattr(library, f"{name}_{entry['name']}_packed")
            packed.restype, packed.argtypes = ctypes.c_int, [ctypes.c_void_p, ctypes.c_void_p]
            batch = getattr(library, f"{name}_{entry['name']}_batch")
            batch.restype, batch.argtypes = ctypes.c_int, [ctypes.c_long] + [ctypes.c_void_p] * count
            self._packed[entry["name"]], self._batches[entry["name"]] = packed, batch

    # --- what was exported -------------------------------------------------------------
    @property
    def directory(self) -> Path:
        return self._directory

    @property
    def manifest(self) -> Manifest:
        """The export's manifest (names, kinds, the model's SHA-256, the functions)."""
        return self._manifest

    @property
    def name(self) -> str:
        """The C prefix of the functions."""
        return self._manifest.name

    @property
    def kind(self) -> str:
        """The primitive kind: position, position-sd, position-warp, orientation or pose."""
        return self._manifest.kind

    @property
    def functions(self) -> list[str]:
        """The generated functions' names (without the prefix)."""
        return list(self._packed)

    @property
    def primitive(self) -> Any:
        """The exported model, loaded from the folder's model file (its certificate checked again)."""
        if self._primitive is None:
            from cdsp.io import load

            self._primitive = load(self._directory / self._manifest.model_file)
        return self._primitive

    # --- calling it --------------------------------------------------------------------
    def caller(self, function: str, **parameters: Any) -> Callable[..., tuple[np.ndarray, ...]]:
        """A fast call of one function for one state at a time (:func:`make_caller`), e.g. ``caller("velocity", goal=g)``.

        Args:
            function: the function's name (:attr:`functions`).
            parameters: every run-time parameter of the function (its inputs that are not
                per state: ``goal``, ``goal_q``, ``goal_x``), each of its size.

        Raises:
            ExportError: no such function.
            ParameterError: a missing, unknown or misshapen parameter.
        """
        entry = self._manifest.entry(function)
        return make_caller(self._packed[function], entry, self._parameters(entry, parameters))

    def packed(self, function: str) -> Any:
        """The ctypes function ``NAME_<function>_packed(in, out)``: every input in one array of doubles,
        every output in another (the manifest's order), for a caller of one's own (``robots.compiled_tick``).

        Raises:
            ExportError: no such function.
        """
        self._manifest.entry(function)
        return self._packed[function]

    def evaluate(self, function: str, *states: Any, **parameters: Any) -> tuple[np.ndarray, ...]:
        """``function`` at one state (arrays of each input's size) or n states ((n, size) arrays), in one C loop.

        Args:
            function: the function's name (:attr:`functions`).
            states: the per-state inputs, in order (e.g. ``x``; for a pose ``x, q``).
            parameters: the run-time parameters (``goal=...``).

        Returns:
            one array per output: (size,) for one state, (n, size) for n (a Jacobian (n, rows, cols)).

        Raises:
            ExportError: no such function, or the C function failed.
            ParameterError: inputs of the wrong number, size or kind (NaN is not checked: it gives NaN).
        """
        entry = self._manifest.entry(function)
        inputs = [a for a in entry["inputs"] if a["per_state"]]
        if len(states) != len(inputs):
            raise ParameterError(f"{function} takes {len(inputs)} state input(s) ({', '.join(a['name'] for a in inputs)}), "
                                 f"got {len(states)}")  # fmt: skip
        arrays, single, n = [], None, None
        for argument, value in zip(inputs, states):
            array = _doubles(value, argument["name"])
            one = array.ndim == 1
            if array.shape[-1:] != (argument["size"],) or array.ndim > 2 or (single is not None and one != single):
                raise ParameterError(f"{function}: expected {argument['name']} of shape ({argument['size']},) or "
                                     f"(n, {argument['size']}), got {array.shape}")  # fmt: skip
            array = np.ascontiguousarray(array.reshape(-1, argument["size"]))
            if n is not None and len(array) != n:
                raise ParameterError(f"{function}: the state inputs hold different numbers of states ({n}, {len(array)})")
            single, n = one, len(array)
            arrays.append(array)
        bound = self._parameters(entry, parameters)
        outputs = [np.empty((n, a["size"])) for a in entry["outputs"]]
        pointers, states_left = [], iter(arrays)
        for argument in entry["inputs"]:
            pointers.append((next(states_left) if argument["per_state"] else bound[argument["name"]]).ctypes.data)
        pointers += [output.ctypes.data for output in outputs]
        if self._batches[function](n, *pointers):
            raise ExportError(f"the compiled function {function}_batch failed")
        results = []
        for argument, output in zip(entry["outputs"], outputs):
            shaped = output.reshape((n, *argument["shape"])) if "shape" in argument else output
            results.append(shaped[0] if single else shaped)
        return tuple(results)

    def _parameters(self, entry: dict[str, Any], given: dict[str, Any]) -> dict[str, np.ndarray]:
        wanted = {a["name"]: a["size"] for a in entry["inputs"] if not a["per_state"]}
        unknown = sorted(set(given) - set(wanted))
        missing = sorted(set(wanted) - set(given))
        if unknown or missing:
            raise ParameterError(f"{entry['name']} takes the parameters {', '.join(wanted) or 'none'}; "
                                 + (f"missing {', '.join(missing)}" if missing else f"unknown {', '.join(unknown)}"))
        out = {}
        for key, size in wanted.items():
            array = np.ascontiguousarray(_doubles(given[key], key))
            if array.shape != (size,) or not np.all(np.isfinite(array)):
                raise ParameterError(f"{entry['name']}: {key} must be {size} finite numbers, got shape {array.shape}")
            out[key] = array
        return out

    def __repr__(self) -> str:
        return f"CompiledLibrary(name={self.name!r}, kind={self.kind!r}, directory={str(self._directory)!r})"


def _load_private_copy(path: Path) -> ctypes.CDLL:
    """``ctypes.CDLL`` of a private copy of the library at ``path``.

    The dynamic loader hands back the library already loaded under the same path, even when the
    file has been replaced since (an export made again into the same folder): loading a copy
    under a new name gives every :class:`CompiledLibrary` the file it checked. The copy is
    removed once loaded (the loader keeps it mapped).
    """
    descriptor, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=tempfile.gettempdir())
    try:
        with os.fdopen(descriptor, "wb") as copy:
            copy.write(path.read_bytes())
        return ctypes.CDLL(name)
    except OSError as exc:
        raise ExportError(f"cannot load the compiled library {path}: {exc}", path=path) from None
    finally:
        Path(name).unlink(missing_ok=True)


def _doubles(value: Any, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be numbers, got {value!r}") from None


def compile_primitive(primitive: Any, *, compiler: str | None = None, allow_uncertified: bool = False,
                      name: str = "cdsp_model", extra_entries: Any = (), extra_description: Any = ()) -> CompiledLibrary:  # fmt: skip
    """Export a primitive (or a model file) into a temporary folder, build it and load it.

    The folder lives as long as the returned library (removed when it is garbage collected).
    ``extra_entries`` and ``extra_description``: more functions and header lines
    (:func:`cdsp.export.export_c`).

    Raises:
        CompilerError: no C compiler, or the build failed.
        ExportError: an uncertified model (without ``allow_uncertified``).
    """
    from cdsp.export.exporter import export_c

    temporary = tempfile.TemporaryDirectory(prefix="cdsp_export_")
    try:
        directory = export_c(primitive, Path(temporary.name) / name, name=name, compiler=compiler,
                             allow_uncertified=allow_uncertified, extra_entries=extra_entries,
                             extra_description=extra_description)  # fmt: skip
        library = CompiledLibrary(directory)
    except BaseException:
        temporary.cleanup()
        raise
    library._temporary = temporary
    if not isinstance(primitive, (str, os.PathLike)):
        library._primitive = primitive
    return library

