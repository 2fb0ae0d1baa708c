"""The generated C sources of an export: CasADi's code of the fields, and the plain API around it.

An export named ``NAME`` has four C files:

- ``NAME_casadi.c``, ``NAME_casadi.h``: what :class:`casadi.CodeGenerator` writes for the
  :mod:`cdsp.export.entry_points` (CasADi's calling convention: arrays of argument pointers and
  work arrays). Self-contained C99: it includes ``<math.h>`` and nothing of CasADi.
- ``NAME.h``, ``NAME.c``: the API a controller calls, one plain function per entry point,
  ``int NAME_velocity(const double *x, const double *goal, double *xdot)``, its batched form
  ``int NAME_velocity_batch(long n, const double *x, const double *goal, double *xdot)`` (the
  per-state arrays hold n states one after the other, the goal is shared), a packed form for
  language bindings (``NAME_velocity_packed(const double *in, double *out)``: every input in
  one array, every output in another; two pointers are what ctypes passes fastest), the model's
  constants (goal, scales, Euler step limit, the SHA-256 of the model file) and, at the top of
  ``NAME.h``, the documentation of :mod:`cdsp.export.description`.

The wrappers keep CasADi's work arrays on the stack, so every function is reentrant.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import casadi as ca

from cdsp.exceptions import ExportError
from cdsp.export.entry_points import Argument, EntryPoint

#: Bumped when the generated API's calling convention changes; the Python loader checks it.
ABI_VERSION = 1


@dataclasses.dataclass(frozen=True)
class Constant:
    """A ``#define NAME_<name>`` of the header: a number, a string or an array initialiser, with a comment."""

    name: str
    value: str
    doc: str


def casadi_function_name(name: str, entry: EntryPoint) -> str:
    """The CasADi-generated function behind an entry point: ``NAME_cs_<entry>``."""
    return f"{name}_cs_{entry.name}"


def write_casadi_code(name: str, entries: list[EntryPoint], directory: Path) -> list[str]:
    """Generate ``NAME_casadi.c`` and ``NAME_casadi.h`` in ``directory``; the file names written."""
    generator = ca.CodeGenerator(f"{name}_casadi.c", {"with_header": True, "casadi_real": "double",
                                                       "casadi_int": "long long int", "verbose": True})  # fmt: skip
    written = []
    for entry in entries:
        functions = [(casadi_function_name(name, entry), entry.function)] if entry.c_code is None else \
            [(f"{name}_cs_{suffix}", helper) for suffix, helper in entry.c_code.helpers]
        for function_name, function in functions:
            # cse: identical subexpressions computed once (the same values: the same operations on the same inputs)
            generator.add(ca.Function(function_name, function.sx_in(), function.call(function.sx_in()),
                                      function.name_in(), function.name_out(), {"cse": True}))  # fmt: skip
            written.append(function_name)
    if len(set(written)) != len(written):
        raise ExportError(f"two generated functions of the export {name!r} have the same name: {sorted(written)}")
    generator.generate(f"{directory}/")
    source = Path(directory) / f"{name}_casadi.c"
    text = internal_helpers(source.read_text())
    hand_written = [entry.c_code for entry in entries if entry.c_code is not None]
    if hand_written:
        text = _before_closing(text, "".join(f"{code.definitions.replace('@NAME@', name)}\n" for code in hand_written))
        declarations = Path(directory) / f"{name}_casadi.h"
        block = "".join(f"{code.declarations.replace('@NAME@', name)}\n" for code in hand_written)
        declarations.write_text(_before_closing(declarations.read_text(), block))
    source.write_text(text)
    return [f"{name}_casadi.c", f"{name}_casadi.h"]


def _before_closing(text: str, block: str) -> str:
    """``block`` inserted before the closing ``extern "C"`` that CasADi's files end with (else at the end)."""
    closing = text.rfind("#ifdef __cplusplus")
    return text[:closing] + block + "\n" + text[closing:] if closing > 0 else text + "\n" + block


#: CasADi's scalar helpers as its code generator writes them (``casadi_real casadi_sq(casadi_real x) ...``).
_HELPER = re.compile(r"^(casadi_real|casadi_int|void|int) (casadi_\w+)\(", re.MULTILINE)
_MINMAX = re.compile(r"^static casadi_real casadi_(fmax|fmin)\(casadi_real x, casadi_real y\) \{\n.*?^\}\n",
                     re.MULTILINE | re.DOTALL)  # fmt: skip


def internal_helpers(text: str) -> str:
    """CasADi's generated C with its helpers (``casadi_sq``, ``casadi_fmax``, ``casadi_fmin``) made ``static``.

    CasADi writes them as external functions: in a shared library (``-fPIC``) a compiler must
    then call each through the procedure linkage table rather than inline it (another library
    could interpose it), and the pose twist makes about 30 such calls per state. Made static,
    they are inlined, and ``fmax``/``fmin`` become a comparison instead of a libm call
    (``x > y ? x : y``; they differ from C's ``fmax`` only at a NaN, where the field's value is
    NaN either way). Text CasADi writes differently is left as it is (only slower).
    """
    text = _HELPER.sub(lambda match: f"static {match.group(1)} {match.group(2)}(", text)
    comparison = {"fmax": ">", "fmin": "<"}
    return _MINMAX.sub(lambda match: (f"static casadi_real casadi_{match.group(1)}(casadi_real x, casadi_real y) "
                                      f"{{ return x {comparison[match.group(1)]} y ? x : y; }}\n"), text)  # fmt: skip


def comment(lines: list[str]) -> str:
    """A C block comment of ``lines`` (a ``*/`` or ``/*`` inside is broken up)."""
    body = "\n".join((" * " + line.replace("*/", "* /").replace("/*", "/ *")).rstrip() for line in lines)
    return f"/*\n{body}\n */"


def _parameters(entry: EntryPoint) -> str:
    inputs = [f"const double *{a.name}" for a in entry.inputs]
    outputs = [f"double *{a.name}" for a in entry.outputs]
    return ", ".join(inputs + outputs)


def _argument_doc(argument: Argument, batch: bool) -> str:
    doubles = f"{argument.size} double{'s' if argument.size != 1 else ''}"
    if batch and argument.per_state:
        return f"  {argument.name}: n x {doubles}, state after state; each {argument.doc}"
    return f"  {argument.name}: {doubles}, {argument.doc}"


def _packed_doc(name: str, entry: EntryPoint) -> list[str]:
    inputs = " then ".join(f"{a.name} ({a.size})" for a in entry.inputs)
    outputs = " then ".join(f"{a.name} ({a.size})" for a in entry.outputs)
    return [f"{name}_{entry.name}_packed: {name}_{entry.name} with its arrays packed, for language bindings",
            f"(one pointer per side: Python's ctypes calls it fastest). in: {inputs}; out: {outputs}."]


def _prototypes(name: str, entry: EntryPoint) -> str:
    single = [f"{name}_{entry.name}: {entry.doc}.", *(_argument_doc(a, False) for a in entry.inputs + entry.outputs)]
    shared = ", ".join(a.name for a in entry.inputs if not a.per_state) or "parameters"
    batch = [f"{name}_{entry.name}_batch: {name}_{entry.name} at n states (the same {shared} for all).",
             *(_argument_doc(a, True) for a in entry.inputs + entry.outputs)]  # fmt: skip
    if not any(not a.per_state for a in entry.inputs):
        batch[0] = f"{name}_{entry.name}_batch: {name}_{entry.name} at n states."
    return (f"{comment(single)}\nint {name}_{entry.name}({_parameters(entry)});\n"
            f"{comment(batch)}\nint {name}_{entry.name}_batch(long n, {_parameters(entry)});\n"
            f"{comment(_packed_doc(name, entry))}\nint {name}_{entry.name}_packed(const double *in, double *out);\n")  # fmt: skip


def header(name: str, description: list[str], constants: list[Constant], entries: list[EntryPoint]) -> str:
    """``NAME.h``: the documentation, the constants and the prototypes."""
    guard = f"{name.upper()}_H"
    defines = "\n".join(f"/* {c.doc} */\n#define {name}_{c.name} {c.value}" for c in constants)
    prototypes = "\n".join(_prototypes(name, entry) for entry in entries)
    return (
        f"{comment(description)}\n#ifndef {guard}\n#define {guard}\n\n#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n"
        f"/* The calling convention of these functions (cdsp's Python loader checks it). */\n"
        f"#define {name}_ABI_VERSION {ABI_VERSION}\n{defines}\n\n"
        f"/* {name}_ABI_VERSION, {name}_KIND and {name}_MODEL_SHA256, from the compiled library. */\n"
        f"int {name}_abi_version(void);\nconst char *{name}_kind(void);\nconst char *{name}_model_sha256(void);\n\n"
        f"{prototypes}\n#ifdef __cplusplus\n}} /* extern \"C\" */\n#endif\n\n#endif /* {guard} */\n"
    )


def _packed_body(name: str, entry: EntryPoint) -> str:
    function = casadi_function_name(name, entry)
    lines = [f"  const casadi_real *arg[{function}_SZ_ARG];", f"  casadi_real *res[{function}_SZ_RES];",
             f"  casadi_int iw[{function}_SZ_IW + 1];", f"  casadi_real w[{function}_SZ_W + 1];"]  # fmt: skip
    offset = 0
    for i, a in enumerate(entry.inputs):
        lines.append(f"  arg[{i}] = in + {offset};")
        offset += a.size
    offset = 0
    for i, a in enumerate(entry.outputs):
        lines.append(f"  res[{i}] = out + {offset};")
        offset += a.size
    lines.append(f"  return {function}(arg, res, iw, w, 0);")
    return "\n".join(lines)


def _body(name: str, entry: EntryPoint, batch: bool) -> str:
    function = casadi_function_name(name, entry)
    lines = [f"  const casadi_real *arg[{function}_SZ_ARG];", f"  casadi_real *res[{function}_SZ_RES];",
             f"  casadi_int iw[{function}_SZ_IW + 1];", f"  casadi_real w[{function}_SZ_W + 1];"]  # fmt: skip
    if not batch:
        lines += [f"  arg[{i}] = {a.name};" for i, a in enumerate(entry.inputs)]
        lines += [f"  res[{i}] = {a.name};" for i, a in enumerate(entry.outputs)]
        lines.append(f"  return {function}(arg, res, iw, w, 0);")
        return "\n".join(lines)
    lines += ["  long i;"]
    lines += [f"  arg[{i}] = {a.name};" for i, a in enumerate(entry.inputs) if not a.per_state]
    lines.append("  for (i = 0; i < n; ++i) {")
    lines += [f"    arg[{i}] = {a.name} + i * {a.size};" for i, a in enumerate(entry.inputs) if a.per_state]
    lines += [f"    res[{i}] = {a.name} + i * {a.size};" for i, a in enumerate(entry.outputs)]
    lines += [f"    if ({function}(arg, res, iw, w, 0)) return 1;", "  }", "  return 0;"]
    return "\n".join(lines)


def source(name: str, kind: str, model_sha256: str, entries: list[EntryPoint]) -> str:
    """``NAME.c``: the plain functions around CasADi's."""
    functions = "\n\n".join(
        f"int {name}_{entry.name}({_parameters(entry)}) {{\n{_body(name, entry, False)}\n}}\n\n"
        f"int {name}_{entry.name}_batch(long n, {_parameters(entry)}) {{\n{_body(name, entry, True)}\n}}\n\n"
        f"int {name}_{entry.name}_packed(const double *in, double *out) {{\n{_packed_body(name, entry)}\n}}"
        for entry in entries
    )
    return (
        f"/* {name}.c: the plain C API of the exported field (see {name}.h); generated by cdsp. */\n"
        f"#include \"{name}_casadi.h\"\n#include \"{name}.h\"\n\n"
        f"int {name}_abi_version(void) {{ return {name}_ABI_VERSION; }}\n"
        f"const char *{name}_kind(void) {{ return \"{kind}\"; }}\n"
        f"const char *{name}_model_sha256(void) {{ return \"{model_sha256}\"; }}\n\n{functions}\n"
    )
