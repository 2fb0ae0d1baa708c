"""``export_c``: a learned primitive as a folder of plain C, built with the system compiler, written atomically.

The folder (``DIR``) holds, for an export named ``NAME``:

=====================  ===================================================================
``NAME.h``             the API and its documentation: units, frames, goal, certificate, hash
``NAME.c``             the plain functions (``NAME_velocity``, ``NAME_twist``, ... and ``_batch``)
``NAME_casadi.c/.h``   CasADi's generated code of the fields and their Jacobians
``NAME_rollout.c``     the example program: a rollout that prints the final distance
``Makefile``           ``make`` builds ``libNAME.so`` and ``NAME_rollout``; ``CMakeLists.txt`` the same
``model.json``         the model file exported (its SHA-256 is in the header and the library)
``cdsp_export.json``   the manifest (:mod:`cdsp.export.manifest`)
``libNAME.so``         the shared library, and ``NAME_rollout`` the program (unless ``build=False``)
=====================  ===================================================================

Only a certified model is exported (a tampered model file is refused by :func:`cdsp.io.load`,
whose certificate check it fails; a ``gmr`` model only with ``allow_uncertified=True``).
Everything is written into a new folder beside ``DIR`` and built there; only then does it
replace ``DIR`` (an earlier export, or an empty folder), so a run that fails, a compiler
error included, leaves an existing ``DIR`` as it was. A ``DIR`` holding anything else than an
export is refused, never overwritten.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.certificates.euler import MAX_SUBSTEPS
from cdsp.exceptions import ExportError, ParameterError
from cdsp.export import build_files, c_api, description, rollout_program
from cdsp.export.c_api import Constant
from cdsp.export.compiler import build as build_library
from cdsp.export.compiler import find_compiler
from cdsp.export.entry_points import EntryPoint, entry_points
from cdsp.export.manifest import MANIFEST, Manifest, sha256_of
from cdsp.io import load, save
from cdsp.primitives.orientation import DEFAULT_TOL as ANGLE_TOL
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.primitives.pose import PosePrimitive
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.state_dependent import StateDependentPrimitive
from cdsp.primitives.warped import WarpedPrimitive
from cdsp.spaces import quaternion as quat

#: The copy of the model file inside an export folder.
MODEL_FILE = "model.json"
#: The C prefix when none is given and the model is not a file.
DEFAULT_NAME = "cdsp_model"
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}\Z")
#: The rotation of the default start of an orientation rollout from its goal [rad].
DEFAULT_TURN = (0.6, -0.4, 0.3)


def c_name(name: str | None, model: Any) -> str:
    """The export's C prefix: ``name``, else the model file's stem made an identifier, else :data:`DEFAULT_NAME`.

    Raises:
        ParameterError: a given ``name`` that is not a C identifier (letters, digits, ``_``; at most 64).
    """
    if name is not None:
        if not isinstance(name, str) or not _IDENTIFIER.match(name):
            raise ParameterError(f"the export's name must be a C identifier (a letter or _, then letters, digits or _, "
                                 f"at most 64), got {name!r}")  # fmt: skip
        return name
    if isinstance(model, (str, os.PathLike)):
        stem = re.sub(r"[^A-Za-z0-9_]", "_", Path(model).stem)[:64]
        if stem and not stem[0].isdigit():
            return stem
        if stem:
            return ("m_" + stem)[:64]
    return DEFAULT_NAME


#: The primitive classes an export knows the field of (exactly these: a subclass may compute another field).
EXPORTABLE = {PositionPrimitive: "position", StateDependentPrimitive: "position-sd", WarpedPrimitive: "position-warp",
              OrientationPrimitive: "orientation", PosePrimitive: "pose"}  # fmt: skip


def _kind(primitive: Any) -> str:
    """The model-file kind of an exportable primitive.

    Raises:
        ExportError: a primitive whose field the export does not generate (a subclass, a pose of other parts).
        ParameterError: not a primitive.
    """
    kind = EXPORTABLE.get(type(primitive))
    if isinstance(primitive, PosePrimitive):
        parts_known = type(primitive.position) in (PositionPrimitive, StateDependentPrimitive) and \
            type(primitive.orientation.field) is PositionPrimitive
        kind = kind if parts_known else None
    elif isinstance(primitive, OrientationPrimitive) and type(primitive.field) is not PositionPrimitive:
        kind = None
    if kind is not None:
        return kind
    name = getattr(primitive, "kind", None)
    if isinstance(name, str):
        raise ExportError(f"cannot export a {name!r} model ({type(primitive).__name__}): the C export generates the "
                          f"fields of {', '.join(EXPORTABLE.values())} models")  # fmt: skip
    raise ParameterError(f"expected a cdsp primitive (position, position-sd, position-warp, orientation or pose) or a model file, "
                         f"got a {type(primitive).__name__}")  # fmt: skip


def _euler_limit(field: PositionPrimitive) -> str:
    limit = field.euler_dt_limit
    return "INFINITY" if np.isinf(limit) else description.number(limit)


def _position_start(field: PositionPrimitive) -> np.ndarray:
    """Where the example rollout starts by default: inside the certified region of a cdsp-sd field, else
    half a length scale from the goal along the diagonal."""
    if isinstance(field, StateDependentPrimitive):
        try:
            samples = field.sample_certified_region(256, seed=0)
        except ParameterError:
            return field.goal.copy()
        return samples[int(np.argmax(np.linalg.norm(samples - field.goal, axis=1)))]
    return field.goal + 0.5 * field.length_scale * np.ones(field.dim) / np.sqrt(field.dim)


def _constants(primitive: Any, kind: str, sha: str) -> tuple[list[Constant], dict[str, Any]]:
    """The header's ``#define``s and the manifest's numbers."""
    n = description.number
    values: dict[str, Any] = {}
    items = [
        Constant("KIND", f'"{kind}"', "the primitive kind (cdsp's model-file kind)"),
        Constant("METHOD", f'"{primitive.method}"', "the learning method"),
        Constant("CERTIFIED", "1" if primitive.certified else "0", "1: the contraction certificate passed cdsp's check"),
        Constant("MODEL_SHA256", f'"{sha}"', "SHA-256 of the model file this code was generated from"),
        Constant("MAX_SUBSTEPS", str(MAX_SUBSTEPS), "a step dt needing more Euler sub-steps than this is refused"),
        Constant("DEFAULT_ANGLE_TOL", n(ANGLE_TOL), "the rollouts' default orientation tolerance [rad]"),
    ]

    def position(field: PositionPrimitive) -> None:
        start = _position_start(field)
        tol = 1e-6 * field.length_scale
        items.extend([
            Constant("STATE_DIM", str(field.dim), "d, the number of coordinates of a position"),
            Constant("GOAL", description.numbers(field.goal), "the learned goal (an initialiser) [data units]"),
            Constant("LENGTH_SCALE", n(field.length_scale), "L [data units]"),
            Constant("TIME_SCALE", n(field.time_scale), "T [s]"),
            Constant("EULER_DT_LIMIT", _euler_limit(field), "the explicit-Euler step limit [s]"),
            Constant("DEFAULT_START", description.numbers(start), "the example rollout's default start"),
            Constant("DEFAULT_TOL", n(tol), "the rollouts' default tolerance, 1e-6 L [data units]"),
        ])  # fmt: skip
        if field.rate is not None:
            items.append(Constant("RATE", n(field.rate), "the certified contraction rate gamma / T [1/s]"))
        values.update({"goal": field.goal.tolist(), "euler_dt_limit": field.euler_dt_limit,
                       "default_start": start.tolist(), "default_tol": tol,
                       "length_scale": field.length_scale})  # fmt: skip

    def orientation(part: OrientationPrimitive, limit_name: str) -> None:
        start = quat.multiply(part.goal, quat.from_rotation_vector(DEFAULT_TURN))
        items.extend([
            Constant("GOAL_Q", description.numbers(part.goal), "the learned goal orientation (w, x, y, z)"),
            Constant(limit_name, _euler_limit(part.field), "the explicit-Euler step limit of the orientation field [s]"),
            Constant("DEFAULT_START_Q", description.numbers(start),
                     "the example rollout's default start orientation (w, x, y, z), 0.78 rad from the goal"),
        ])  # fmt: skip
        values.update({"goal_q": part.goal.tolist(), limit_name.lower(): part.field.euler_dt_limit,
                       "default_start_q": start.tolist()})  # fmt: skip

    if isinstance(primitive, PosePrimitive):
        position(primitive.position)
        items.append(Constant("POSITION_EULER_DT_LIMIT", _euler_limit(primitive.position),
                              "the position part's explicit-Euler step limit [s]"))  # fmt: skip
        orientation(primitive.orientation, "ORIENTATION_EULER_DT_LIMIT")
    elif isinstance(primitive, OrientationPrimitive):
        orientation(primitive, "EULER_DT_LIMIT")
        items.append(Constant("DEFAULT_TOL", n(1e-6), "unused by an orientation rollout (see DEFAULT_ANGLE_TOL)"))
    else:
        position(primitive)
    return items, values


def _read_model(model: Any, staging: Path) -> tuple[Any, Path | None, str]:
    """The primitive, the model file (None for a primitive) and its SHA-256; ``staging/model.json`` holds the file's bytes.

    Raises:
        ModelFileError: a model file that cdsp refuses to load (tampered, corrupt, not a model).
        ParameterError: neither a model file nor a primitive.
    """
    target = staging / MODEL_FILE
    if isinstance(model, (str, os.PathLike)):
        path = Path(model)
        primitive = load(path)  # re-checks the certificate: an edited file is refused here
        shutil.copyfile(path, target)
        return primitive, path, sha256_of(target)
    _kind(model)
    save(model, target)
    return model, None, sha256_of(target)


@contextlib.contextmanager
def _replacing_folder(directory: Path) -> Iterator[Path]:
    """A new folder beside ``directory`` that replaces it when the block succeeds (see the module docstring).

    Raises:
        ExportError: ``directory`` is a file, or a folder that holds something else than an export.
    """
    if directory.exists() and not directory.is_dir():
        raise ExportError(f"{directory}: expected a folder for the export, but this is a file", path=directory)
    if directory.is_dir() and any(directory.iterdir()) and not (directory / MANIFEST).is_file():
        raise ExportError(f"{directory}: the folder holds files that are not a cdsp export; give a new or empty "
                          "folder (an earlier export is replaced, anything else is never overwritten)",
                          path=directory)  # fmt: skip
    parent = directory.parent
    parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".export", dir=parent))
    try:
        yield staging
        staging.chmod(0o755)
        if directory.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".old", dir=parent))
            os.replace(directory, old / directory.name)
            try:
                os.replace(staging, directory)
            except BaseException:
                os.replace(old / directory.name, directory)  # put the earlier export back
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, directory)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def export_c(
    model: Any,
    directory: str | os.PathLike,
    *,
    name: str | None = None,
    build: bool = True,
    compiler: str | None = None,
    allow_uncertified: bool = False,
    extra_entries: Sequence[EntryPoint] = (),
    extra_description: Sequence[str] = (),
) -> Path:
    """Export a primitive's field (and its Jacobian) as plain C: CasADi code generation, no CasADi runtime.

    The goal is an input of every generated function (changing it needs no new export); the
    header ``NAME.h`` documents units, frames, the goal, the certificate and the model file's
    SHA-256. See the module docstring for the folder's files, docs/export.md for their use.

    Args:
        model: a model file (``cdsp fit`` or :func:`cdsp.save`; loaded, so its certificate is
            checked again) or a primitive (position, cdsp-sd, cdsp-warp, orientation or pose).
        directory: the export folder; created (with its parents), or replaced when it holds an
            earlier export or nothing.
        name: the C prefix of the generated functions (default: the model file's stem, or
            ``cdsp_model``).
        build: also build ``libNAME.so`` and the rollout program with the system C compiler.
        compiler: the compiler command (default ``$CC``, else cc, gcc or clang).
        allow_uncertified: export a model without a certificate (``gmr``); the header says so.
        extra_entries: more functions for the library, after the field's own
            (:class:`~cdsp.export.entry_points.EntryPoint`; ``robots.compiled_tick`` adds an
            arm's whole control tick this way).
        extra_description: lines for the header's documentation, after the model's (``NAME``
            stands for the export's prefix).

    Returns:
        The export folder.

    Raises:
        ModelFileError: a model file that cdsp refuses (tampered with, corrupt, not a model file).
        ExportError: an uncertified model (without ``allow_uncertified``), or a ``directory``
            that is a file or a folder of other files.
        CompilerError: no C compiler, or the build failed (nothing is written then).
        ParameterError: a ``name`` that is not a C identifier, or a ``model`` that is no primitive.
    """
    import casadi

    import cdsp

    directory = Path(directory)
    name = c_name(name, model)
    if build:
        find_compiler(compiler)  # before any work: no compiler is a one-line error
    with _replacing_folder(directory) as staging:
        primitive, source, sha = _read_model(model, staging)
        kind = _kind(primitive)
        if not primitive.certified and not allow_uncertified:
            raise ExportError(
                f"{source or 'the primitive'}: the {kind} model (method {primitive.method!r}) has no contraction "
                "certificate, so nothing guarantees that the exported field converges; export a certified model "
                "(cdsp, seds, cdsp-sd), or ask for it explicitly (--allow-uncertified, allow_uncertified=True)",
                path=source)  # fmt: skip
        entries = entry_points(primitive) + list(extra_entries)
        names = [entry.name for entry in entries]
        if len(set(names)) != len(names):
            raise ParameterError(f"the export would have two functions of the same name: {', '.join(names)}")
        versions = {"cdsp": cdsp.__version__, "casadi": casadi.__version__}
        constants, values = _constants(primitive, kind, sha)
        model_file = f"a primitive in memory, saved as {MODEL_FILE}" if source is None else f"{source} (copied as {MODEL_FILE})"
        lines = description.describe(primitive, name=name, model_file=model_file, model_sha256=sha, versions=versions)
        lines += [line.replace("NAME", name) for line in extra_description]
        written = [MODEL_FILE, *c_api.write_casadi_code(name, entries, staging)]
        texts = {
            f"{name}.h": c_api.header(name, lines, constants, entries),
            f"{name}.c": c_api.source(name, kind, sha, entries),
            f"{name}_rollout.c": rollout_program.program(name, kind, getattr(primitive, "dim", 3)),
            "Makefile": build_files.makefile(name),
            "CMakeLists.txt": build_files.cmake_lists(name),
        }
        for file_name, text in texts.items():
            (staging / file_name).write_text(text, encoding="utf-8")
        written += list(texts)
        built = build_library(staging, name, compiler=compiler) if build else []
        written += built
        Manifest(
            name=name, kind=kind, method=primitive.method, certified=bool(primitive.certified), model_file=MODEL_FILE,
            model_sha256=sha, entry_points=tuple(entry.to_dict() for entry in entries), constants=values,
            library=built[0] if built else None, program=built[1] if len(built) > 1 else None,
            files={file_name: sha256_of(staging / file_name) for file_name in written}, versions=versions,
        ).write(staging)  # fmt: skip
    return directory
