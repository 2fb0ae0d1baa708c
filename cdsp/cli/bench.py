"""``cdsp bench SUITE``: the benchmarks. Each suite builds its own options beside its code in :mod:`cdsp.bench`.

Every suite keeps each finished task in ``DIR/tasks/`` as it finishes and continues a stopped
run with ``--resume`` (:mod:`cdsp.bench.journal`). SIGINT (Ctrl-C) or SIGTERM stops a run
at once, keeping what finished: exit code 130 or 143 (128 + the signal's number).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import sys
from collections.abc import Callable
from typing import Any

from cdsp.cli._common import check_destination
from cdsp.exceptions import MissingExtraError

#: Benchmark suites, in the order ``cdsp bench --help`` lists them: :mod:`cdsp.bench.commands` has
#: ``register_<suite>(suites)`` for each, which adds its sub-parser of ``cdsp bench`` and sets its
#: ``handler`` (the suite's module, ``cdsp.bench.<suite>``, is imported when it runs).
SUITES: tuple[str, ...] = ("lasa", "orientation", "robottasks", "intent")


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
    try:
        commands_module = importlib.import_module("cdsp.bench.commands")
    except MissingExtraError as exc:  # cdsp.bench checks its extra on import
        missing = exc
        bench = commands.add_parser("bench", help="run a benchmark (needs the bench extra)",
                                    description="Run a benchmark.")  # fmt: skip
        bench.add_argument("arguments", nargs=argparse.REMAINDER)

        def unavailable(args: argparse.Namespace) -> int:
            raise missing

        bench.set_defaults(handler=unavailable)
        return
    from cdsp.bench.options import EPILOG

    bench = commands.add_parser(
        "bench", help="run a benchmark", description="Run a benchmark.",
    )
    suites = bench.add_subparsers(dest="suite", metavar="SUITE", required=True)
    for name in SUITES:
        getattr(commands_module, f"register_{name}")(suites)
    for suite in suites.choices.values():
        suite.set_defaults(handler=interruptible(suite.get_default("handler")))
    bench.epilog = EPILOG


def interruptible(handler: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """A suite's handler that reports a stop by SIGINT / SIGTERM and exits 128 + the signal's number."""
    if getattr(handler, "interruptible", False):
        return handler

    @functools.wraps(handler)
    def run(args: argparse.Namespace) -> int:
        from cdsp.bench.runner import BenchmarkInterrupted

        check_destination(args.out, "--out", folder=True)  # every suite writes into a folder: refuse it before the work
        args.executor.check_installed()
        try:
            return handler(args)
        except BenchmarkInterrupted as exc:
            kept = ""
            if exc.done is not None:
                kept = f": {exc.done} of {exc.total} task(s) finished"
                if exc.folder is not None:
                    kept += f", kept in {exc.folder}; run the same command with --resume to continue"
            print(f"cdsp bench {args.suite}: {exc}{kept}", file=sys.stderr, flush=True)
            return exc.exit_code

    run.interruptible = True  # type: ignore[attr-defined]
    return run
