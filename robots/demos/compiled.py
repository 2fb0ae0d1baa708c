"""The demos' ``--compiled`` option: the learned primitive's field exported as C and built, for the control tick.

:func:`compiled_library` exports the primitive with :func:`cdsp.export.compile_primitive` (CasADi
code generation, the system C compiler, a temporary folder) and loads the library; the demos
then play the primitive on the compiled field (:func:`tick_field`: the time law in Python
around it), or with ``--untimed-field`` the compiled field alone
(:class:`cdsp.export.CompiledPositionField`, :class:`cdsp.export.CompiledPoseField`, one C call
per tick): the same runs as the Python primitive, to rounding.
"""

from __future__ import annotations

import time
from typing import Any

from cdsp.export import (
    CompiledLibrary,
    compile_primitive,
    compiled_field,
    compiled_primitive,
)
from cdsp.export.compiler import find_compiler


def check_compiler(args: Any) -> None:
    """With ``--compiled``, refuse a machine without a C compiler before any work.

    Raises:
        CompilerError: no C compiler (the demos print it on one line, exit code 2).
    """
    if getattr(args, "compiled", False):
        find_compiler()


def compiled_library(primitive: Any) -> tuple[CompiledLibrary, float]:
    """The primitive's built C library and the seconds the export and the build took.

    Raises:
        CompilerError: no C compiler, or the build failed (the demos print it on one line, exit code 2).
    """
    tic = time.perf_counter()
    library = compile_primitive(primitive, name="demo_field")
    return library, time.perf_counter() - tic


def tick_field(library: CompiledLibrary, primitive: Any, *, timed: bool) -> Any:
    """What the control tick evaluates with ``--compiled``.

    ``timed``: the primitive whose field evaluations call the library
    (:func:`cdsp.export.compiled_primitive`), so the tick's rollout step, time law and coupling
    included, runs in Python around the compiled field: the law is a factor computed from the
    field's values and metric (and a pull towards reproductions of the same field), so this is
    the timed primitive itself, to rounding. Otherwise the compiled field alone (one C call per
    tick: :func:`cdsp.export.compiled_field`), the untimed field.
    """
    return compiled_primitive(library, primitive) if timed else compiled_field(library)


def describe(library: CompiledLibrary, seconds: float, *, timed: bool = True) -> str:
    """The summary line of a demo played with its compiled field."""
    around = ("the time law and the rollout step in Python around it" if timed
              else "the untimed field alone (--untimed-field)")  # fmt: skip
    return (f"  field: compiled C (cdsp export, CasADi-generated: {', '.join(library.functions)}), "
            f"exported and built in {seconds:.1f} s; {around}")  # fmt: skip
