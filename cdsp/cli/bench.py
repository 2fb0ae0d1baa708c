"""``cdsp bench SUITE``: the benchmarks. Suites other than LASA live beside their benchmark code.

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
from pathlib import Path
from typing import Any

from cdsp.cli._common import (
    _METHODS,
    EXIT_ERROR,
    EXIT_OK,
    _components,
    _method_list,
    _name_list,
    _positive_float,
    _positive_int,
    check_destination,
)

#: Benchmark modules that add their own suite: each has ``register(suites)``, which adds a
#: sub-parser of ``cdsp bench`` and sets its ``handler``.
SUITE_MODULES: tuple[str, ...] = ("cdsp.bench.orientation", "cdsp.bench.robottasks", "cdsp.bench.intent")


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
    bench = commands.add_parser(
        "bench", help="run a benchmark", description="Run a benchmark.",
    )
    suites = bench.add_subparsers(dest="suite", metavar="SUITE", required=True)
    lasa = suites.add_parser(
        "lasa",
        help="LASA handwriting benchmark",
        description="Fit each method on each LASA motion, reproduce the test demonstrations "
        "from their starts, and write DIR/results.json, DIR/grid_<method>.png and "
        "DIR/metrics.png. Protocol 'all' trains and tests on the 7 demonstrations; "
        "'holdout' trains on demonstrations 1-4 and tests on 5-7.",
    )
    lasa.add_argument("--shapes", type=_name_list, default=None, metavar="S1,S2",
                      help="comma-separated LASA motions (default: all 30)")
    lasa.add_argument("--methods", type=_method_list, default=["cdsp", "seds", "gmr"],
                      metavar="M1,M2", help="comma-separated methods from "
                      f"{','.join(_METHODS)} (default: cdsp,seds,gmr)")
    lasa.add_argument("--protocol", choices=("all", "holdout"), default="all",
                      help="evaluation protocol (default: all)")
    lasa.add_argument("--out", type=Path, default=Path("bench_lasa"), metavar="DIR",
                      help="output folder (default: ./bench_lasa)")
    lasa.add_argument("--jobs", type=_positive_int, default=2, metavar="N",
                      help="parallel worker processes (default 2)")
    lasa.add_argument("--components", type=_components, default=None, metavar="K|K1,K2|auto",
                      help="Gaussian components, as for 'cdsp fit' (default: cdsp.fit's)")
    lasa.add_argument("--gamma", type=_positive_float, default=None, metavar="G",
                      help="contraction rate (default: fit's default)")
    lasa.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    lasa.add_argument("--no-figures", action="store_true", help="write results.json only")
    lasa.add_argument("-q", "--quiet", action="store_true",
                      help="no progress bar or per-task lines")
    add_resume_option(lasa)
    lasa.set_defaults(handler=_run_lasa)
    for name in SUITE_MODULES:
        importlib.import_module(name).register(suites)
    for suite in suites.choices.values():
        suite.set_defaults(handler=interruptible(suite.get_default("handler")))
    bench.epilog = EPILOG


#: What ``--help`` says about task files, --resume and interruption.
EPILOG = (
    "Each finished task is written to DIR/tasks/ as it finishes; --resume continues a stopped run "
    "of the same configuration (and refuses another one), and a new run first moves an earlier "
    "run's results to DIR/previous/. SIGINT (Ctrl-C) or SIGTERM stops a run within about a second, "
    "keeping the finished tasks and writing DIR/results.json with \"complete\": false. Exit codes: "
    "0 done, 2 bad input, 130 stopped by SIGINT, 143 stopped by SIGTERM."
)


def add_resume_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--resume`` to a suite's parser (every suite has it)."""
    parser.add_argument("--resume", action="store_true",
                        help="continue the stopped run in DIR: reuse its finished tasks (DIR/tasks/) if its "
                        "configuration is this one, refuse otherwise")  # fmt: skip
    parser.epilog = EPILOG


def interruptible(handler: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """A suite's handler that reports a stop by SIGINT / SIGTERM and exits 128 + the signal's number."""
    if getattr(handler, "interruptible", False):
        return handler

    @functools.wraps(handler)
    def run(args: argparse.Namespace) -> int:
        from concurrent.futures.process import BrokenProcessPool

        from cdsp.bench.runner import BenchmarkInterrupted

        check_destination(args.out, "--out", folder=True)  # every suite writes into a folder: refuse it before the work
        try:
            return handler(args)
        except BrokenProcessPool:
            print(f"cdsp bench {args.suite}: error: a worker process died while running a task (killed, or out of "
                  f"memory?); the finished tasks are kept in {args.out / 'tasks'}: run the same command with --resume "
                  "to continue (fewer --jobs use less memory)", file=sys.stderr, flush=True)  # fmt: skip
            return EXIT_ERROR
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


def _run_lasa(args: argparse.Namespace) -> int:
    from cdsp.bench.lasa import format_table, run_lasa_benchmark

    options: dict[str, Any] = {"seed": args.seed}
    if args.components is not None:
        options["n_components"] = args.components
    if args.gamma is not None:
        options["gamma"] = args.gamma
    document = run_lasa_benchmark(
        args.shapes,
        args.methods,
        protocol=args.protocol,
        out_dir=args.out,
        jobs=args.jobs,
        fit_options=options,
        figures=not args.no_figures,
        progress=not args.quiet,
        resume=args.resume,
    )
    n_shapes = len(document["config"]["shapes"])
    print(
        f"LASA protocol {args.protocol}, {n_shapes} motion(s), "
        f"{len(args.methods)} method(s), {document['wall_s']:.1f} s"
    )
    print(format_table(document))
    written = ["results.json"]
    if not args.no_figures:
        written += [f"grid_{method}.png" for method in args.methods] + ["metrics.png"]
    print(f"wrote {', '.join(str(args.out / name) for name in written)}")
    return EXIT_OK
