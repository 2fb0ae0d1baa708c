"""``cdsp export MODEL --to c DIR``: a model's field as plain C, built with the system compiler (docs/export.md).

The model file is loaded (so its certificate is checked again: a tampered file is refused),
its field and Jacobian are generated with CasADi, built into ``DIR/libNAME.so`` and the
example program ``DIR/NAME_rollout``, which is then run once from its default start to show
that the compiled field converges. Errors (an uncertified model, no C compiler, a DIR that
holds other files) are one line on stderr with exit code 2; a failed run leaves an existing
DIR as it was.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cdsp.cli._common import EXIT_OK, _progress, check_destination


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
    export = commands.add_parser(
        "export",
        help="export a saved model's field as plain C code (CasADi code generation) and build it",
        description="Generate the field of a saved model (position, cdsp-sd, cdsp-warp, orientation or pose) and its "
        "Jacobian as plain C with CasADi, with a header documenting units, frames, the goal (a run-time "
        "input), the certificate and the model file's SHA-256, a Makefile, a CMakeLists.txt and a rollout "
        "program; build the shared library and the program with the system C compiler. Only certified "
        "models are exported.",
        epilog="Exit codes: 0 exported; 2 bad input (a refused or uncertified model, no C compiler, a DIR "
        "holding other files; an existing DIR is then left as it was). See docs/export.md.",
    )
    export.add_argument("model", type=Path, help="model file written by 'cdsp fit'")
    export.add_argument("directory", type=Path, metavar="DIR",
                        help="export folder (created; an earlier export there is replaced)")
    export.add_argument("--to", choices=("c",), default="c", help="target language (c, the default)")
    export.add_argument("--name", default=None, metavar="NAME",
                        help="C prefix of the generated functions (default: the model file's name)")
    export.add_argument("--no-build", action="store_true", help="write the sources only (no compiler needed)")
    export.add_argument("--cc", default=None, metavar="COMPILER", help="C compiler (default $CC, else cc, gcc or clang)")
    export.add_argument("--allow-uncertified", action="store_true",
                        help="export a model without a certificate (gmr); the header says so")
    export.set_defaults(handler=_run_export)  # fmt: skip


def _run_export(args: argparse.Namespace) -> int:
    import subprocess
    import time

    from cdsp.export import export_c
    from cdsp.export.manifest import Manifest

    check_destination(args.directory, "DIR", folder=True)
    tic = time.perf_counter()
    directory = export_c(args.model, args.directory, name=args.name, build=not args.no_build, compiler=args.cc,
                         allow_uncertified=args.allow_uncertified)  # fmt: skip
    manifest = Manifest.read(directory)
    seconds = time.perf_counter() - tic
    print(f"exported {args.model} ({manifest.kind}, method {manifest.method}) to {directory} as C "
          f"in {seconds:.1f} s:")  # fmt: skip
    print(f"  {manifest.name}.h           the API and its documentation (units, frames, goal, certificate, "
          f"model SHA-256 {manifest.model_sha256[:12]}...)")  # fmt: skip
    print(f"  {manifest.name}.c, {manifest.name}_casadi.c   the fields and their Jacobians "
          f"({', '.join(entry['name'] for entry in manifest.entry_points)})")  # fmt: skip
    print(f"  {manifest.name}_rollout.c   the example rollout; Makefile and CMakeLists.txt build both")
    if manifest.library is None:
        _progress("not built (--no-build): run 'make' in the folder")
        return EXIT_OK
    print(f"  {manifest.library}, {manifest.program}   built")
    done = subprocess.run([str(directory / manifest.program)], capture_output=True, text=True, timeout=60, check=False)
    first = done.stdout.strip().splitlines()[0] if done.stdout.strip() else done.stderr.strip()
    print(f"  ./{manifest.program} (from its default start, dt 0.01 s): {first}")
    return EXIT_OK
