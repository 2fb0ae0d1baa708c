"""The ``cdsp`` command line: one module per subcommand in this package.

Examples::

    cdsp fit --lasa Angle -o angle.json
    cdsp fit demo1.csv demo2.csv demo3.csv -o reach.json --components 4
    cdsp rollout angle.json --start=-180,10 -o path.csv
    cdsp bench lasa --shapes Angle,Sine --out results/lasa

Exit codes: 0 on success, 2 on a usage error or a cdsp error (bad demonstrations, a
failed fit, an unreadable model file, ...), which is reported on stderr as one line,
without a traceback; 130 when interrupted.
"""


from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from cdsp.cli._common import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    UsageError,
    _join_vector_values,
    _one_line,
    _version,
)
from cdsp.cli.fit import read_demonstration_file
from cdsp.exceptions import CdspError

__all__ = ["build_parser", "main", "read_demonstration_file"]

#: Modules of the subcommands, in the order ``cdsp --help`` lists them; each has
#: ``register(subparsers)``, which adds its parser and sets ``handler``.
COMMAND_MODULES = (
    "cdsp.cli.fit",
    "cdsp.cli.info",
    "cdsp.cli.rollout",
    "cdsp.cli.play",
    "cdsp.cli.demo",
    "cdsp.cli.bench",
)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``cdsp`` command line.

    Args:
        argv: Arguments without the program name; defaults to ``sys.argv[1:]``.

    Returns:
        The process exit code: 0 on success, 2 on a usage or cdsp error, 130 when
        interrupted.
    """
    parser = build_parser()
    arguments = _join_vector_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = parser.parse_args(arguments)
    except SystemExit as exc:  # argparse has printed usage and message (or --help)
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    try:
        return args.handler(args)
    except UsageError as exc:
        print(f"cdsp {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except CdspError as exc:
        print(f"cdsp {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cdsp {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"cdsp {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED



def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``cdsp`` command and its subcommands."""
    parser = argparse.ArgumentParser(
        prog="cdsp",
        description="Learn contracting dynamical-system movement primitives (CDSP) from "
        "demonstrations, roll them out, and benchmark them.",
    )
    parser.add_argument("--version", action="version", version=f"cdsp {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(commands)
    return parser
