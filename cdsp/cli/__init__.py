"""The ``cdsp`` command line: one module per subcommand in this package.

Examples::

    cdsp fit --lasa Angle -o angle.json
    cdsp fit demo1.csv demo2.csv demo3.csv -o reach.json --components 4
    cdsp rollout angle.json --start=-180,10 -o path.csv
    cdsp bench lasa --shapes Angle,Sine --out results/lasa

Exit codes: 0 on success; 1 when ``cdsp play`` or ``cdsp demo`` ran but a run did not
converge within the joint limits, or ``cdsp library fit`` / ``cdsp tune`` ran but a skill's fit
failed; 2 on a usage error or a cdsp error (bad demonstrations,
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
from typing import Any, NoReturn

from cdsp.cli._common import (
    EXIT_BUG,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    _join_vector_values,
    _one_line,
    _version,
)
from cdsp.cli._flags import with_flags
from cdsp.cli.fit import read_demonstration_file
from cdsp.exceptions import CdspError, RegionWarning, UsageError

__all__ = ["build_parser", "main", "read_demonstration_file"]

#: Modules of the subcommands, in the order ``cdsp --help`` lists them; each has
#: ``register(subparsers)``, which adds its parser and sets ``handler``.
COMMAND_MODULES = (
    "cdsp.cli.fit",
    "cdsp.cli.info",
    "cdsp.cli.rollout",
    "cdsp.cli.export",
    "cdsp.cli.play",
    "cdsp.cli.demo",
    "cdsp.cli.bench",
    "cdsp.cli.library",
    "cdsp.cli.tune",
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
    except CdspError as exc:  # the library's message, with the options of this command that fix it
        message = with_flags(_one_line(exc), _options(parser, args))
        print(f"cdsp {args.command}: error: {message}", file=sys.stderr)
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


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` that names an unknown command (``cdsp --bogus``) instead of saying
    that COMMAND is required; its sub-parsers (``cdsp bench``, ``cdsp demo``) are of this class too."""

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: Any = None) -> Any:
        self._words = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(args, namespace)

    def error(self, message: str) -> NoReturn:  # argparse's error exits
        required = "the following arguments are required: "
        choices = next((a for a in self._actions if isinstance(a, argparse._SubParsersAction)), None)
        unknown = None
        if choices is not None and message.startswith(required) and choices.metavar in message[len(required):].split(", "):
            unknown = next((word for word in getattr(self, "_words", []) if not self._known_option(word)), None)
        elif choices is not None and message.startswith(f"argument {choices.metavar}: invalid choice: "):
            unknown = next((word for word in getattr(self, "_words", []) if not word.startswith("-")), None)
        if unknown is not None:
            message = (f"unknown {choices.metavar.lower()} {unknown!r}; expected one of: {', '.join(choices.choices)} "
                       f"({self.prog} {choices.metavar} --help for each)")  # fmt: skip
        return super().error(message)

    def _known_option(self, word: str) -> bool:
        name = word.split("=", 1)[0]
        return word in ("-", "--") or (name.startswith("-") and any(option.startswith(name) for option in self._option_string_actions))


class _LazyVersion(argparse._VersionAction):
    """``--version``: the version is read from the package metadata when asked, not to build the parser."""

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        self.version = f"cdsp {_version()}"
        super().__call__(parser, *args, **kwargs)


def _options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> set[str]:
    """The option strings of the (sub)command that ``args`` ran, e.g. those of ``cdsp fit``."""
    current = parser
    while True:
        choices = next((a for a in current._actions if isinstance(a, argparse._SubParsersAction)), None)
        name = None if choices is None else getattr(args, choices.dest, None)
        if name is None or name not in choices.choices:
            return set(current._option_string_actions)
        current = choices.choices[name]


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``cdsp`` command and its subcommands."""
    parser = _Parser(
        prog="cdsp",
        description="Learn contracting dynamical-system movement primitives (CDSP) from "
        "demonstrations, roll them out, and benchmark them.",
    )
    parser.add_argument("--version", action=_LazyVersion)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(commands)
    return parser
