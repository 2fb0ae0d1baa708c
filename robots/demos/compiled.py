"""The demos' ``--compiled`` option: the learned primitive's field exported as C and built, for the control tick.

:func:`compiled_library` exports the primitive with :func:`cdsp.export.compile_primitive` (CasADi
code generation, the system C compiler, a temporary folder) and loads the library; the demos
then play :class:`cdsp.export.CompiledPositionField` or :class:`cdsp.export.CompiledPoseField`
in place of the Python primitive: the same field to rounding, one C call per tick.
"""

from __future__ import annotations

import time
from typing import Any

from cdsp.export import CompiledLibrary, compile_primitive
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


def describe(library: CompiledLibrary, seconds: float) -> str:
    """The summary line of a demo played with its compiled field."""
    return (f"  field: compiled C (cdsp export, CasADi-generated: {', '.join(library.functions)}), "
            f"exported and built in {seconds:.1f} s")  # fmt: skip
