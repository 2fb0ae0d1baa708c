"""The benchmark suites' command-line options, kept apart from their code so that building the
``cdsp`` parser (``cdsp bench SUITE --help``) loads none of the benchmarks' packages.

Each ``register_<suite>(suites)`` adds ``cdsp bench <suite>`` to the bench sub-parsers; its
handler imports the suite's module (``cdsp.bench.<suite>``) when the suite runs;
``cdsp/cli/bench.py`` calls them.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cdsp._argument_types import (
    components,
    method_list,
    name_list,
    positive_float,
    positive_int,
)
from cdsp.bench.options import add_resume_option
from cdsp.executor import add_executor_option
from cdsp.methods import NAMES

#: ``cdsp bench lasa``: the protocols and the default number of workers (:mod:`cdsp.bench.lasa` uses these).
PROTOCOLS: tuple[str, ...] = ("all", "holdout")
DEFAULT_JOBS = 2

#: ``cdsp bench robottasks``: its protocols (:mod:`cdsp.bench.robottasks` uses these).
ROBOTTASKS_PROTOCOLS: tuple[str, ...] = ("all", "holdout")


def _handler(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    """The handler ``module.name``, imported when the suite runs (not to build the parser)."""

    def run(args: argparse.Namespace) -> int:
        handler: Callable[[argparse.Namespace], int] = getattr(importlib.import_module(module), name)
        return handler(args)

    return run


def register_lasa(suites: Any) -> None:
    """Add ``cdsp bench lasa`` to the bench suites."""
    lasa = suites.add_parser(
        "lasa",
        help="LASA handwriting benchmark",
        description="Fit each method on each LASA motion, reproduce the test demonstrations "
        "from their starts, and write DIR/results.json, DIR/grid_<method>.png and "
        "DIR/metrics.png. Protocol 'all' trains and tests on the 7 demonstrations; "
        "'holdout' trains on demonstrations 1-4 and tests on 5-7.",
    )
    lasa.add_argument("--shapes", type=name_list, default=None, metavar="S1,S2",
                      help="comma-separated LASA motions (default: all 30)")
    lasa.add_argument("--methods", type=method_list, default=["cdsp", "seds", "gmr"],
                      metavar="M1,M2", help="comma-separated methods from "
                      f"{','.join(NAMES)} (default: cdsp,seds,gmr)")
    lasa.add_argument("--protocol", choices=PROTOCOLS, default="all",
                      help="evaluation protocol (default: all)")
    lasa.add_argument("--out", type=Path, default=Path("bench_lasa"), metavar="DIR",
                      help="output folder (default: ./bench_lasa)")
    lasa.add_argument("--jobs", type=positive_int, default=DEFAULT_JOBS, metavar="N",
                      help=f"parallel worker processes (default {DEFAULT_JOBS})")
    lasa.add_argument("--components", type=components, default=None, metavar="K|K1,K2|auto",
                      help="Gaussian components, as for 'cdsp fit' (default: cdsp.fit's)")
    lasa.add_argument("--gamma", type=positive_float, default=None, metavar="G",
                      help="contraction rate (default: fit's default)")
    lasa.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    lasa.add_argument("--no-figures", action="store_true", help="write results.json only")
    lasa.add_argument("-q", "--quiet", action="store_true",
                      help="no progress bar or per-task lines")
    add_resume_option(lasa)
    add_executor_option(lasa)
    lasa.set_defaults(handler=_handler("cdsp.bench.lasa", "_run_cli"))  # fmt: skip


def register_orientation(suites: Any) -> None:
    """Add ``cdsp bench orientation`` to the bench suites."""
    parser = suites.add_parser(
        "orientation", help="synthetic orientation benchmark against the Cartesian DMP",
        description="Learn 50 synthetic orientation motions with cdsp and the Cartesian quaternion DMP "
        "(movement-primitives), reproduce from the demonstrations' starts and from 20 perturbed starts; "
        "write DIR/results.json, DIR/quaternions.png and DIR/errors.png.",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path("bench_orientation"), metavar="DIR", help="output folder")
    parser.add_argument("--motions", type=int, default=None, metavar="N", help="run only the first N motions")
    parser.add_argument("--jobs", type=int, default=2, metavar="N", help="worker processes (default 2)")
    parser.add_argument("--no-figures", action="store_true", help="write results.json only")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    add_resume_option(parser)
    add_executor_option(parser)
    parser.set_defaults(handler=_handler("cdsp.bench.orientation", "_run_cli"))


def register_robottasks(suites: Any) -> None:
    """Add ``cdsp bench robottasks`` to the bench suites."""
    parser = suites.add_parser(
        "robottasks", help="pose primitives on the recorded robottasks poses, against the Cartesian DMP",
        description="Learn pose primitives from the recorded poses in DATA (every DIR/<task>.npy: an array "
        "(demonstrations, samples, 7) of px,py,pz [cm], qw,qx,qy,qz, as openbox.npy, pouring.npy and "
        "bottle2shelf.npy of the public set), protocols all and holdout, side by side with the Cartesian DMP; "
        "write DIR/results.json and DIR/errors.png.",
    )  # fmt: skip
    parser.add_argument("--data", type=Path, required=True, metavar="DIR",
                        help="folder holding the recordings, one <task>.npy per task")
    parser.add_argument("--out", type=Path, default=Path("bench_robottasks"), metavar="DIR", help="output folder")
    parser.add_argument("--tasks", type=name_list, default=None, metavar="T1,T2",
                        help="comma-separated tasks: names of DIR/<task>.npy files (default: every .npy recording in DIR)")
    parser.add_argument("--protocols", type=_protocols, default=None, metavar="P1,P2",
                        help="comma-separated protocols from all,holdout (default: both; holdout needs more than 6 "
                        "demonstrations per task)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N", help="worker processes (default 2)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    add_resume_option(parser)
    add_executor_option(parser)
    parser.set_defaults(handler=_handler("cdsp.bench.robottasks", "_run_cli"))


def _protocols(text: str) -> tuple[str, ...]:
    """``cdsp bench robottasks --protocols``: protocols from all, holdout."""
    names = tuple(dict.fromkeys(name_list(text.lower())))
    unknown = [name for name in names if name not in ROBOTTASKS_PROTOCOLS]
    if unknown:
        raise argparse.ArgumentTypeError(f"expected protocols from {','.join(ROBOTTASKS_PROTOCOLS)}, got {','.join(unknown)}")
    return names


def register_intent(suites: Any) -> None:
    """Add ``intent`` to the ``cdsp bench`` suites (an argparse subparsers object)."""
    parser = suites.add_parser(
        "intent", help="intention inference on synthetic reaches (ANIE, G-MMIE, baselines)",
        description="Train on one synthetic subject, test on the same subject (experiment 1) and on new "
        "subjects with online learning (experiment 2); write DIR/results.json and "
        "DIR/accuracy_vs_observed.png. The reaches are synthetic (cdsp.intent.simulator).",
    )
    parser.add_argument("--out", type=Path, default=Path("bench_intent"), metavar="DIR",
                        help="output folder (default: ./bench_intent)")
    parser.add_argument("--quick", action="store_true", help="a few reaches only (smoke test)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="first simulator seed (default 0); the run uses S, S+1, ..., S+N-1")
    parser.add_argument("--seeds", type=int, default=5, metavar="N",
                        help="number of simulator seeds; every score is reported as mean and sd over them (default 5)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N", help="worker processes (default 2)")
    parser.add_argument("--no-figures", action="store_true", help="write results.json only")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    add_resume_option(parser)
    add_executor_option(parser)
    parser.set_defaults(handler=_handler("cdsp.bench.intent", "run_from_args"))
