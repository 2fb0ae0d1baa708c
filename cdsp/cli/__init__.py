"""The ``cdsp`` command line: one module per subcommand in this package.

Examples::

    cdsp fit --lasa Angle -o angle.json
    cdsp fit demo1.csv demo2.csv demo3.csv -o reach.json --components 4
    cdsp rollout angle.json --start=-180,10 -o path.csv
    cdsp bench lasa --shapes Angle,Sine --out results/lasa

Exit codes: 0 on success; 1 when ``cdsp play`` or ``cdsp demo`` ran but a run did not
converge within the joint limits; 2 on a usage error or a cdsp error (bad demonstrations,
a failed fit, an unreadable model file, an output path that cannot be written, ...), which
is reported on stderr as one line, without a traceback; 130 when interrupted. Warnings
(a cdsp-sd state leaving its certified region) are printed on stderr as one line each.
Anything else is a bug in cdsp: it is shown with its traceback and exits 70.
"""


from __future__ import annotations

import argparse
import importlib
import sys
import traceback
import warnings
from collections.abc import Sequence
from typing import Any

from cdsp.cli._common import (
    EXIT_BUG,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    _join_vector_values,
    _one_line,
    _version,
)
from cdsp.cli.fit import read_demonstration_file
from cdsp.exceptions import CdspError, RegionWarning, UsageError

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
        The process exit code: 0 on success, 1 when a ``play`` or ``demo`` run failed, 2 on
        a usage or cdsp error, 130 when interrupted, 70 on an internal error (a bug).
    """
    parser = build_parser()
    arguments = _join_vector_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = parser.parse_args(arguments)
    except SystemExit as exc:  # argparse has printed usage and message (or --help)
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", RegionWarning)  # every run that leaves its region says so
            warnings.showwarning = _one_line_warning(args.command)
            return args.handler(args)
    except UsageError as exc:
        print(f"cdsp {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except CdspError as exc:
        print(f"cdsp {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:
        # a two-path call (os.replace of a temporary file) names the user's destination second
        name = exc.filename2 or exc.filename
        where = f"{name}: " if name else ""
        print(f"cdsp {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"cdsp {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception:  # not the toolkit's own error: a bug, shown as one
        traceback.print_exc()
        print(f"cdsp {args.command}: internal error (a bug in cdsp, not in your input): please report it "
              "with the traceback above", file=sys.stderr)  # fmt: skip
        return EXIT_BUG


def _one_line_warning(command: str) -> Any:
    """A ``warnings.showwarning`` that prints ``cdsp COMMAND: warning: ...`` on one line."""

    def show(message: Warning | str, category: type[Warning], *_: Any, **__: Any) -> None:
        print(f"cdsp {command}: warning: {_one_line(message)}", file=sys.stderr)

    return show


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
