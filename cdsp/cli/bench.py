"""``cdsp bench SUITE``: the benchmarks. Suites other than LASA live beside their benchmark code."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any

from cdsp.cli._common import (
    EXIT_OK,
    _METHODS,
    _components,
    _method_list,
    _name_list,
    _positive_float,
    _positive_int,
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
    lasa.set_defaults(handler=_run_lasa)
    for name in SUITE_MODULES:
        importlib.import_module(name).register(suites)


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
