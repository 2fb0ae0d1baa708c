"""The system C compiler: finding it and building an export's library and rollout program with it.

:func:`find_compiler` takes the compiler named by the caller, else ``$CC``, else the first of
``cc``, ``gcc``, ``clang`` on the ``PATH``; none is a :class:`~cdsp.exceptions.CompilerError`
that says so (the command line prints it on one line, exit code 2). :func:`build` compiles the
two C sources once into position-independent objects (in parallel) and links both the shared
library and the program from them, with the flags of :mod:`cdsp.export.build_files`.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
from pathlib import Path

from cdsp.exceptions import CompilerError
from cdsp.export.build_files import OPTIMISATION

#: Compilers tried, in order, when neither the caller nor ``$CC`` names one.
CANDIDATES = ("cc", "gcc", "clang")

#: Longest a compiler may run on one file [s] (the pose code, Jacobians included, takes a few seconds).
TIMEOUT = 300.0


def find_compiler(compiler: str | None = None) -> list[str]:
    """The compiler command (a program and its own arguments, e.g. ``["gcc"]`` or ``["ccache", "gcc"]``).

    Raises:
        CompilerError: the named compiler (or ``$CC``) is not a program on the PATH, or none of
            :data:`CANDIDATES` is installed.
    """
    named = compiler if compiler is not None else os.environ.get("CC") or None
    if named is not None:
        command = shlex.split(named)
        if not command or shutil.which(command[0]) is None:
            where = "" if compiler is not None else " (from $CC)"
            raise CompilerError(f"the C compiler {named!r}{where} was not found on the PATH; install one (e.g. gcc) "
                                "or name another", compiler=named)  # fmt: skip
        return command
    for candidate in CANDIDATES:
        if shutil.which(candidate) is not None:
            return [candidate]
    raise CompilerError(
        f"no C compiler found (tried $CC, {', '.join(CANDIDATES)} on the PATH): install one (e.g. 'apt install gcc') "
        "to build the exported code, or export the sources only (cdsp export --no-build, export_c(..., build=False))"
    )


def library_file(name: str) -> str:
    """The shared library's file name: ``libNAME.so`` (``.dylib`` on macOS)."""
    return f"lib{name}.dylib" if os.uname().sysname == "Darwin" else f"lib{name}.so"


def _run(commands: list[list[str]], directory: Path) -> None:
    """Run the commands side by side in ``directory``; CompilerError with the compiler's output if one fails."""
    running = [(command, subprocess.Popen(command, cwd=directory, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                          text=True)) for command in commands]  # fmt: skip
    failed = None
    for command, process in running:
        try:
            output, _ = process.communicate(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
            output = f"(stopped after {TIMEOUT:g} s) {output}"
        if process.returncode != 0 and failed is None:
            failed = (command, output)
    if failed is not None:
        command, output = failed
        last = " ".join(output.strip().splitlines()[-3:])[:400]
        raise CompilerError(f"compiling the exported code failed: {shlex.join(command)}: {last}", path=directory,
                            compiler=command[0], output=output)  # fmt: skip


def build(directory: Path, name: str, *, compiler: str | None = None, program: bool = True) -> list[str]:
    """Build ``libNAME.so`` (and ``NAME_rollout``) in ``directory`` from the generated sources.

    Returns:
        The file names built.

    Raises:
        CompilerError: no compiler, or a compilation that failed (with its output).
    """
    cc = find_compiler(compiler)
    flags = [*OPTIMISATION, "-fPIC"]
    sources = [f"{name}.c", f"{name}_casadi.c"] + ([f"{name}_rollout.c"] if program else [])
    objects = [source[:-2] + ".o" for source in sources]
    try:
        _run([[*cc, *flags, "-c", source, "-o", target] for source, target in zip(sources, objects)], directory)
        library = library_file(name)
        links = [[*cc, "-shared", "-o", library, objects[0], objects[1], "-lm"]]
        if program:
            links.append([*cc, "-o", f"{name}_rollout", *objects, "-lm"])
        _run(links, directory)
    except OSError as exc:  # the compiler vanished or cannot be executed
        raise CompilerError(f"cannot run the C compiler {cc[0]!r}: {exc.strerror or exc}", path=directory,
                            compiler=cc[0]) from None  # fmt: skip
    finally:
        for target in objects:
            (directory / target).unlink(missing_ok=True)
    return [library] + ([f"{name}_rollout"] if program else [])
